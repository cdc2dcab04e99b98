"""Montana's contact equations (the paper's eq. 1, with errata 5's ``R_psi``).

For a finger surface ``f`` and an object surface ``o`` in contact, with Gauss frames whose
normals are opposite, ``psi`` is the angle between their x axes defined by

    R [x_o, y_o] = [x_f, y_f] R_psi,   R_psi = [[cos psi, -sin psi], [-sin psi, -cos psi]],

(``R`` the object's orientation relative to the finger). With ``omega = (w_x, w_y)`` the
angular velocity of the **object relative to the finger** in the finger's contact frame, no
slip and no spin (soft finger, ``w_z = 0``) give

    alpha_f' = M_f^-1 K_r^-1 [w_y, -w_x]^T
    alpha_o' = M_o^-1 R_psi M_f alpha_f'
    psi'     = T_f M_f alpha_f' + T_o M_o alpha_o'
    K_r      = K_f + R_psi K_o R_psi.

Montana writes them for the finger relative to the object (``-omega``), which is the paper's
``[-w_y, w_x]``. Derivation: equate the contact point's velocity on both surfaces (no slip)
and differentiate ``R n_o = -n_f``; ``psi'`` follows from differentiating the definition of
``psi`` (see ``docs/kinematics.md``).
"""

from __future__ import annotations

import numpy as np

from dexroll.geometry.forms import MontanaForms


def r_psi(psi: np.ndarray) -> np.ndarray:
    """Montana's reflection ``R_psi``, ``(n,) -> (n, 2, 2)`` (determinant -1, symmetric)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([np.stack([c, -s], -1), np.stack([-s, -c], -1)], -2)


def contact_rates(
    finger: MontanaForms, obj: MontanaForms, psi: np.ndarray, omega: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rates of the contact coordinates and of ``psi`` (see the module docstring).

    Parameters
    ----------
    finger, obj : MontanaForms
        Forms of the finger and of the object at the contact, ``n`` points.
    psi : (n,) float
    omega : (n, 2) float
        Object's angular velocity relative to the finger, finger contact-frame x and y parts.

    Returns
    -------
    alpha_f_dot : (n, 2) float
    alpha_o_dot : (n, 2) float
    psi_dot : (n,) float
    """
    psi = np.asarray(psi, float).reshape(-1)
    omega = np.atleast_2d(np.asarray(omega, float))
    Rp = r_psi(psi)
    Kr = finger.K + Rp @ obj.K @ Rp
    w = np.stack([omega[:, 1], -omega[:, 0]], -1)
    tf = np.linalg.solve(Kr, w[..., None])[..., 0]  # M_f alpha_f'
    af = np.linalg.solve(finger.M, tf[..., None])[..., 0]
    to = np.einsum("nij,nj->ni", Rp, tf)  # M_o alpha_o'
    ao = np.linalg.solve(obj.M, to[..., None])[..., 0]
    psi_dot = np.einsum("ni,ni->n", finger.T, tf) + np.einsum("ni,ni->n", obj.T, to)
    return af, ao, psi_dot
