"""The simulated cell: the PyBullet world, the UR5e and its gripper, cameras (and a second process
that renders them, for the teleop window), kinematics, the fingertip sensors and the contact
phases of their stream. Imports only `utils`.
"""
