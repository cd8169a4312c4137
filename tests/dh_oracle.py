"""The tests' independent oracle: a textbook D-H product, written from the convention and nothing of ocon.

T_j = Rz(theta_j) Tz(d_j) Tx(a_j) Rx(alpha_j) (DESIGN.md section 11); frame 0 = ``base``.
"""

import numpy as np


def textbook_dh(theta, d, a, alpha):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
    )


def textbook_frames(joints, rows, base=None):
    """[F_0 = base, F_1, ..., F_n] for joint angles (n,) and D-H rows (n, 3) of [a, alpha, d]."""
    out = [np.eye(4) if base is None else np.asarray(base, dtype=float)]
    for th, (a, al, d) in zip(joints, rows, strict=True):
        out.append(out[-1] @ textbook_dh(th, d, a, al))
    return out
