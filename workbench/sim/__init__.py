"""The simulated cell: the PyBullet world, the UR5e and its gripper, cameras, kinematics, the
fingertip sensors and the contact phases of their stream. Imports only `utils`.
"""
