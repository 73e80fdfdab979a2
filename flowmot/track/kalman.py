"""A batched linear Kalman filter for AB3DMOT's 10-D constant-velocity model.

State ``[x, y, z, θ, l, w, h, vx, vy, vz]``, measurement ``[x, y, z, θ, l,
w, h]`` (``H`` = identity on the first seven states). The constants are
those of AB3DMOT's 2020 code (``AB3DMOT_libs/kalman_filter.py``):
``P0 = diag(10 x7, 1e4 x3)``, ``Q = diag(1 x7, 0.01 x3)``, ``R = I7``, time
step one frame. Written by hand in numpy, batched over tracks (``(T, 10)``
states, ``(T, 10, 10)`` covariances) so one frame costs a few array calls
whatever the number of tracks; the covariance update uses the Joseph form
(as filterpy does), which keeps ``P`` symmetric positive definite.
"""

from __future__ import annotations

import numpy as np

STATE_DIM = 10
MEAS_DIM = 7

P0 = np.diag([10.0] * 7 + [1e4] * 3)
Q = np.diag([1.0] * 7 + [0.01] * 3)
R = np.eye(MEAS_DIM)
H = np.eye(MEAS_DIM, STATE_DIM)


def transition_matrix(dt: float = 1.0) -> np.ndarray:
    """``F`` of the constant-velocity model: centre += dt * velocity, rest carried over."""
    f = np.eye(STATE_DIM)
    f[0, 7] = f[1, 8] = f[2, 9] = dt
    return f


def initial_state(measurements: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States (velocity 0) and covariances ``P0`` for new tracks from ``(T, 7)`` measurements."""
    z = np.asarray(measurements, dtype=np.float64).reshape(-1, MEAS_DIM)
    x = np.zeros((len(z), STATE_DIM))
    x[:, :MEAS_DIM] = z
    return x, np.broadcast_to(P0, (len(z), STATE_DIM, STATE_DIM)).copy()


def predict(
    x: np.ndarray, p: np.ndarray, f: np.ndarray, q: np.ndarray = Q
) -> tuple[np.ndarray, np.ndarray]:
    """Kalman predict: ``x' = F x``, ``P' = F P Fᵀ + Q`` for every track."""
    return x @ f.T, f @ p @ f.T + q


def update(
    x: np.ndarray, p: np.ndarray, z: np.ndarray, r: np.ndarray = R
) -> tuple[np.ndarray, np.ndarray]:
    """Kalman update with ``H = [I7 | 0]`` for every track.

    ``S = H P Hᵀ + R``, ``K = P Hᵀ S⁻¹``, ``x' = x + K (z - H x)``,
    ``P' = (I - K H) P (I - K H)ᵀ + K R Kᵀ`` (Joseph form).

    Args:
        x: ``(T, 10)`` predicted states. p: ``(T, 10, 10)`` covariances.
        z: ``(T, 7)`` measurements. r: ``(7, 7)`` measurement noise.
    """
    if len(x) == 0:
        return x.copy(), p.copy()
    innovation = z - x[:, :MEAS_DIM]
    s = p[:, :MEAS_DIM, :MEAS_DIM] + r
    p_ht = p[:, :, :MEAS_DIM]  # P Hᵀ: (T, 10, 7)
    # K = P Hᵀ S⁻¹  <=>  Kᵀ = S⁻ᵀ (P Hᵀ)ᵀ, and S is symmetric
    gain = np.linalg.solve(s, np.swapaxes(p_ht, 1, 2)).swapaxes(1, 2)
    x_new = x + np.einsum("tij,tj->ti", gain, innovation)
    i_kh = np.eye(STATE_DIM) - gain @ H
    p_new = i_kh @ p @ np.swapaxes(i_kh, 1, 2) + gain @ r @ np.swapaxes(gain, 1, 2)
    return x_new, p_new
