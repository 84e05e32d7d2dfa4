"""SciPy Radau references of the mechanisms of several degrees of freedom,
written from their equations (docs/systems.md) and classical mechanics, not
from the project's code.

The drive train is two inertias coupled by a spring-damper shaft. The arm's
equations are Spong's closed form for a planar two-link arm, angles from the
downward vertical; `arm_lagrangian` is its Lagrangian written from the
links' centre-of-mass positions, which `tests/test_mechanisms.py` checks the
closed form against by finite differences of the Euler-Lagrange equation.
"""

import numpy as np
from helpers import _radau_in_pieces, lugre_force_np, lugre_rhs_np

#: A LuGre contact as (sigma0, sigma1, sigma2, Fc, Fs, Vs), in N m and rad.
DRIVE_MOTOR = (50.0, 0.316, 0.002, 0.03, 0.05, 0.05)
DRIVE_LOAD = (100.0, 1.0, 0.005, 0.08, 0.12, 0.03)
ARM_SHOULDER = (200.0, 2.0, 0.01, 0.1, 0.15, 0.05)
ARM_ELBOW = (100.0, 0.5, 0.005, 0.05, 0.08, 0.05)

#: The arm's links: m1, m2 (kg), l1, lc1, lc2 (m), I1, I2 (kg m^2), g (m/s^2).
ARM = dict(m1=1.0, m2=0.8, l1=0.3, lc1=0.15, lc2=0.125, I1=7.5e-3, I2=4.2e-3, g=9.81)


def _lugre(v, z, contact):
    sigma0, sigma1, sigma2, Fc, Fs, Vs = contact
    dz = lugre_rhs_np(v, z, sigma0, Fc, Fs, Vs)
    return lugre_force_np(v, z, sigma0, sigma1, sigma2, Fc, Fs, Vs), dz


def drive_train_reference(
    duration=2.0,
    dt=1e-3,
    rtol=1e-10,
    Jm=2e-3,
    Jl=1e-2,
    k=20.0,
    d=0.02,
    amplitude=0.2,
    frequency=0.5,
    motor=DRIVE_MOTOR,
    load=DRIVE_LOAD,
):
    """Radau solution `(ts, ys)` of the two-mass drive train driven by the
    motor torque `amplitude*sin(2*pi*frequency*t)`; ys columns
    `[qm, ql, wm, wl, zm, zl]` (rad, rad/s, rad)."""

    def rhs(t, y):
        qm, ql, wm, wl, zm, zl = y
        tau = amplitude * np.sin(2 * np.pi * frequency * t)
        Fm, dzm = _lugre(wm, zm, motor)
        Fl, dzl = _lugre(wl, zl, load)
        shaft = k * (qm - ql) + d * (wm - wl)
        return [wm, wl, (tau - shaft - Fm) / Jm, (shaft - Fl) / Jl, dzm, dzl]

    atol = np.array([1e-13] * 4 + [1e-17, 1e-17])
    return _radau_in_pieces(rhs, np.zeros(6), duration, dt, rtol, atol, [])


def arm_mass_matrix(q2, m1, m2, l1, lc1, lc2, I1, I2, g):
    """Spong's M(q) of the planar two-link arm, kg m^2."""
    del g
    c2 = np.cos(q2)
    m22 = I2 + m2 * lc2**2
    m12 = m22 + m2 * l1 * lc2 * c2
    m11 = I1 + m1 * lc1**2 + I2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2)
    return np.array([[m11, m12], [m12, m22]])


def arm_accelerations(q, qd, tau, m1, m2, l1, lc1, lc2, I1, I2, g):
    """`q''` (rad/s^2) from `M q'' + C + G = tau` (`tau` every torque at the
    joints, friction's included)."""
    h = m2 * l1 * lc2 * np.sin(q[1])
    coriolis = np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])
    gravity = g * np.array(
        [
            (m1 * lc1 + m2 * l1) * np.sin(q[0]) + m2 * lc2 * np.sin(q[0] + q[1]),
            m2 * lc2 * np.sin(q[0] + q[1]),
        ]
    )
    M = arm_mass_matrix(q[1], m1, m2, l1, lc1, lc2, I1, I2, g)
    return np.linalg.solve(M, tau - coriolis - gravity)


def arm_lagrangian(q, qd, m1, m2, l1, lc1, lc2, I1, I2, g):
    """T - V of the arm from its links' centre-of-mass velocities and
    heights (angles from the downward vertical), J."""
    a1, a2 = q[0], q[0] + q[1]
    w1, w2 = qd[0], qd[0] + qd[1]
    # centre-of-mass velocities: derivatives of (l sin a, -l cos a)
    v1 = lc1 * w1 * np.array([np.cos(a1), np.sin(a1)])
    v2 = l1 * w1 * np.array([np.cos(a1), np.sin(a1)]) + lc2 * w2 * np.array(
        [np.cos(a2), np.sin(a2)]
    )
    kinetic = 0.5 * (m1 * v1 @ v1 + m2 * v2 @ v2 + I1 * w1**2 + I2 * w2**2)
    heights = -m1 * lc1 * np.cos(a1) - m2 * (l1 * np.cos(a1) + lc2 * np.cos(a2))
    return kinetic - g * heights


def arm_reference(
    duration=2.0,
    dt=1e-3,
    rtol=1e-10,
    torques=(1.0, 0.3),
    frequencies=(0.5, 0.8),
    shoulder=ARM_SHOULDER,
    elbow=ARM_ELBOW,
    links=None,
):
    """Radau solution `(ts, ys)` of the arm from rest hanging down, joint
    torques `torques[i]*sin(2*pi*frequencies[i]*t)`; ys columns
    `[q1, q2, q1', q2', z1, z2]`."""
    links = dict(ARM if links is None else links)

    def rhs(t, y):
        q, qd, z = y[:2], y[2:4], y[4:]
        F1, dz1 = _lugre(qd[0], z[0], shoulder)
        F2, dz2 = _lugre(qd[1], z[1], elbow)
        drive = np.array(
            [a * np.sin(2 * np.pi * f * t) for a, f in zip(torques, frequencies)]
        )
        qdd = arm_accelerations(q, qd, drive - np.array([F1, F2]), **links)
        return [*qd, *qdd, dz1, dz2]

    atol = np.array([1e-13] * 4 + [1e-17, 1e-17])
    return _radau_in_pieces(rhs, np.zeros(6), duration, dt, rtol, atol, [])
