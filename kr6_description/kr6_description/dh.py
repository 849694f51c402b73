"""Standard Denavit-Hartenberg transforms (thesis eq. 3.3), vectorised over batches."""

from __future__ import annotations

import numpy as np

from kr6_description.model import RobotModel


def dh_transforms(theta: np.ndarray, d: np.ndarray, a: np.ndarray,
                  alpha: np.ndarray) -> np.ndarray:
    """``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` for broadcastable arrays; shape (..., 4, 4).

    Thesis eq. 3.3: the pose of DH frame i in DH frame i-1.
    """
    theta, d, a, alpha = np.broadcast_arrays(*(np.asarray(x, dtype=float)
                                               for x in (theta, d, a, alpha)))
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    out = np.zeros(theta.shape + (4, 4))
    out[..., 0, 0] = ct
    out[..., 0, 1] = -st * ca
    out[..., 0, 2] = st * sa
    out[..., 0, 3] = a * ct
    out[..., 1, 0] = st
    out[..., 1, 1] = ct * ca
    out[..., 1, 2] = -ct * sa
    out[..., 1, 3] = a * st
    out[..., 2, 1] = sa
    out[..., 2, 2] = ca
    out[..., 2, 3] = d
    out[..., 3, 3] = 1.0
    return out


def dh_chain(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """Poses of DH frames 1..6 in base_link for joint vectors q (..., 6): (..., 6, 4, 4).

    Thesis eq. 4.1: ``X_B6 = T1 T2 T3 T4 T5 T6``; DH frame 6 is the flange.
    """
    q = np.asarray(q, dtype=float)
    local = dh_transforms(q + model.theta_offset, model.d, model.a, model.alpha)
    out = np.empty_like(local)
    out[..., 0, :, :] = local[..., 0, :, :]
    for i in range(1, local.shape[-3]):
        out[..., i, :, :] = out[..., i - 1, :, :] @ local[..., i, :, :]
    return out
