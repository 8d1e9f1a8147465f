"""Compiled inner loops of the control step: the limit ratchet and the observation/reward pass.

Both run on every control step of every episode. In numpy they cost more than the physics
itself (many tiny array operations; benchmarks/bench_env.py), so they are numba functions over
the raw mjData arrays. They are the only implementation: the dm_control Environment and the
fast loop call the same ones. ``cache=True`` keeps the compiled code on disk for new worker
processes.
"""

from __future__ import annotations

import math

import numba


@numba.njit(cache=True)
def advance_ratchet(qpos, jnt_range, qpos_idx, joint_ids, nominal, threshold):  # pragma: no cover
    """Hold each joint violating its nominal range by more than ``threshold`` where it is.

    Bullet's limit constraint stops a larger violation from growing but never pushes it back,
    so the limit follows the joint inwards only; within the threshold the nominal limit acts.
    Returns how many limits are held away from their nominal value.
    """
    held = 0
    for k in range(qpos_idx.shape[0]):
        q = qpos[qpos_idx[k]]
        j = joint_ids[k]
        lo, hi = nominal[k, 0], nominal[k, 1]
        if q < lo - threshold:
            jnt_range[j, 0] = max(jnt_range[j, 0], q)
            held += 1
        else:
            jnt_range[j, 0] = lo
        if q > hi + threshold:
            jnt_range[j, 1] = min(jnt_range[j, 1], q)
            held += 1
        else:
            jnt_range[j, 1] = hi
    return held


@numba.njit(cache=True)
def measure(
    qpos,
    qvel,
    xipos,
    xanchor,
    geom_xpos,
    geom_xmat,  # mjData views
    index,
    constants,  # layouts: AntPhysics.kernel_index, Walk._kernel_constants
    action,
    feet_contact,
    obs,
    terms,
    previous_potential,
):  # pragma: no cover
    """pybullet's calc_state and reward terms in one pass; returns (potential, alive).

    Writes ``obs`` (28), ``terms`` (alive, progress, electricity, joints_at_limit,
    feet_collision) and ``feet_contact`` (this step's contacts, shown in the next observation).
    """
    n_joints = 8
    # index: [0] body count, [1:9] joint qpos addresses, [9:17] joint dof addresses,
    # [17:21] foot geoms, [21:29] joint ids.
    n_bodies = index[0]
    # constants: [0:8] range mid, [8:16] range half, [16:20] foot half length, [20:24] foot
    # radius, then target x, target y, dt, initial z, alive z, clip, velocity scale,
    # electricity, stall, limit cost, contact distance, centroid point count.
    target_x, target_y, dt = constants[24], constants[25], constants[26]
    initial_z, alive_z, clip = constants[27], constants[28], constants[29]
    vel_scale, electricity, stall = constants[30], constants[31], constants[32]
    limit_cost, contact_distance, n_points = constants[33], constants[34], constants[35]

    cx = 0.0
    cy = 0.0
    for b in range(1, n_bodies):
        cx += xipos[b, 0]
        cy += xipos[b, 1]
    for k in range(n_joints):
        cx += xanchor[index[21 + k], 0]
        cy += xanchor[index[21 + k], 1]
    cx /= n_points
    cy /= n_points
    z = qpos[2]

    w, x, y, qz = qpos[3], qpos[4], qpos[5], qpos[6]
    roll = math.atan2(2.0 * (w * x + y * qz), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = min(1.0, max(-1.0, 2.0 * (w * y - qz * x)))
    pitch = math.asin(sin_pitch)
    yaw = math.atan2(2.0 * (w * qz + x * y), 1.0 - 2.0 * (y * y + qz * qz))

    dx = target_x - cx
    dy = target_y - cy
    angle = math.atan2(dy, dx) - yaw
    cos_yaw = math.cos(yaw)
    sin_yaw = math.sin(yaw)
    obs[0] = z - initial_z
    obs[1] = math.sin(angle)
    obs[2] = math.cos(angle)
    obs[3] = vel_scale * (cos_yaw * qvel[0] + sin_yaw * qvel[1])
    obs[4] = vel_scale * (-sin_yaw * qvel[0] + cos_yaw * qvel[1])
    obs[5] = vel_scale * qvel[2]
    obs[6] = roll
    obs[7] = pitch

    at_limit = 0
    power = 0.0
    effort = 0.0
    for k in range(n_joints):
        relative = (qpos[index[1 + k]] - constants[k]) / constants[8 + k]
        speed = 0.1 * qvel[index[9 + k]]
        obs[8 + 2 * k] = relative
        obs[9 + 2 * k] = speed
        if abs(relative) > 0.99:
            at_limit += 1
        power += abs(action[k] * speed)
        effort += action[k] * action[k]
    for f in range(4):
        obs[24 + f] = feet_contact[f]

    finite = True
    for i in range(obs.shape[0]):
        value = obs[i]
        if not math.isfinite(value):
            finite = False
        elif value > clip:
            obs[i] = clip
        elif value < -clip:
            obs[i] = -clip

    alive = finite and obs[0] + initial_z > alive_z
    potential = -math.sqrt(dx * dx + dy * dy) / dt
    terms[0] = 1.0 if alive else -1.0
    terms[1] = potential - previous_potential
    terms[2] = electricity * power / n_joints + stall * effort / n_joints
    terms[3] = limit_cost * at_limit
    terms[4] = 0.0

    for f in range(4):
        g = index[17 + f]
        lowest = geom_xpos[g, 2] - abs(geom_xmat[g, 8]) * constants[16 + f] - constants[20 + f]
        feet_contact[f] = 1.0 if lowest < contact_distance else 0.0
    return potential, alive
