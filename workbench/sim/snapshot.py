"""What a render depends on, copied from one PyBullet world into another (a mirror that renders
delayed frames, or the teleop window's render process)."""

from __future__ import annotations

from .bullet import pb


def snapshot(world) -> list[tuple]:
    """Every body's (base position, base orientation, joint positions): what a render depends on."""
    cl, out = world.client, []
    for k in range(pb.getNumBodies(physicsClientId=cl)):
        body = pb.getBodyUniqueId(k, physicsClientId=cl)
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=cl)
        n = pb.getNumJoints(body, physicsClientId=cl)
        joints = [s[0] for s in pb.getJointStates(body, range(n), physicsClientId=cl)] if n else []
        out.append((body, pos, orn, joints))
    return out


def apply_snapshot(world, state: list[tuple]) -> None:
    cl = world.client
    for body, pos, orn, joints in state:
        pb.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=cl)
        for j, q in enumerate(joints):
            pb.resetJointState(body, j, q, physicsClientId=cl)
