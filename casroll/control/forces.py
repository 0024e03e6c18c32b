"""Contact-force measures: normal force, tangential force, friction-cone and torsion margins.

``lam`` holds ``[F1x, F1y, F1z, M1z, F2x, F2y, F2z, M2z]`` per sample (see
``casroll.model.system``): the force of each arm on the object in the object's contact frame,
whose z axis is the object's outward normal. So the compressive normal force is
``fn = -Fz`` and a contact that pulls on the object has ``fn < 0``.
"""

from __future__ import annotations

import numpy as np

from casroll.model.layout import LAMBDA

__all__ = ["force_measures"]


def force_measures(lam, mu: float, mu_torsion: float | None = None) -> dict[str, np.ndarray]:
    """Per-contact force measures of contact forces ``lam`` (..., 8).

    Parameters
    ----------
    lam : array (..., 8)
    mu : float
        Coulomb friction coefficient.
    mu_torsion : float, optional
        Torsional friction coefficient [m] (``|Mz| <= mu_torsion fn``); without it the
        torsion margin is not computed.

    Returns
    -------
    dict with arrays (..., 2): ``normal`` = fn [N], ``tangential`` = ``|Ft|`` [N],
    ``cone_margin`` = ``mu fn - |Ft|`` [N], ``moment`` = ``|Mz|`` [N m] and, with
    ``mu_torsion``, ``torsion_margin`` = ``mu_torsion fn - |Mz|`` [N m].
    """
    lam = np.asarray(lam, dtype=float)
    if lam.shape[-1] != LAMBDA.size:
        raise ValueError(
            f"contact forces must have {LAMBDA.size} entries per sample, got shape {lam.shape}"
        )
    fn = -lam[..., LAMBDA.indices(("F1z", "F2z"))]
    ft = np.stack([np.linalg.norm(lam[..., LAMBDA[f"Ft{k}"]], axis=-1) for k in (1, 2)], axis=-1)
    mz = np.abs(lam[..., LAMBDA.indices(("M1z", "M2z"))])
    out = {"normal": fn, "tangential": ft, "cone_margin": mu * fn - ft, "moment": mz}
    if mu_torsion is not None:
        out["torsion_margin"] = mu_torsion * fn - mz
    return out
