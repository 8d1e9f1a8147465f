"""The ant as a controller meets it: 28 numbers observed, 8 torques out.

One definition for the two rooms of floor 1 that need them and may not import each other: the
body (``antmorph.env``: the task's observation and action arrays, the Gymnasium spaces) and the
networks (``antmorph.policies``: a spec's input and output layers). tests/test_policies.py ties
them to what the MuJoCo model and the observation kernel actually have (8 actuators; 8 body
values, a position and a speed per joint, a contact per foot).
"""

OBS_DIM = 28
"""Observation length: height, heading (sin, cos), 3 velocities, roll, pitch; 8 joints' relative
positions and speeds; 4 feet contacts (AntBulletEnv-v0's order)."""

ACT_DIM = 8
"""Action length: one torque per hip and ankle, in [-1, 1]."""
