"""The two-arm system's public, typed, frozen blocks (SX): its symbols, the world frames at
a contact, the kinematic block and the dynamic block (documented shapes). Made by
:class:`casroll.system.TwoArmSystem` (``sym``, ``contact_frames``, ``kinematics``,
``dynamics``) and consumed by control, ocp and codegen; ``casroll.system`` re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

__all__ = ["ContactFrames", "Dynamics", "Kinematics", "Symbols"]


@dataclass(frozen=True, eq=False)
class Symbols:
    """The system's SX symbols (sizes from the layout).

    ``q`` (nq), ``U`` (10), ``nu`` (nnu), ``x = [q, U, nu]`` (nx), ``tau`` (ntau) and
    ``qd`` a free nq-vector for ``q'`` (the constraint matrices are its Jacobians).
    ``sym["x"]`` works too.
    """

    q: ca.SX
    U: ca.SX
    nu: ca.SX
    x: ca.SX
    tau: ca.SX
    qd: ca.SX

    def __getitem__(self, key: str) -> ca.SX:
        return getattr(self, key)


@dataclass(frozen=True, eq=False)
class ContactFrames:
    """World quantities at one contact, SX in the system's ``q`` and ``U``.

    Attributes (shapes)
    -------------------
    U : (5) this contact's ``[u_eff, v_eff, u_obj, v_obj, psi]``.
    p_arm, R_arm : (3), (3x3) the effector frame (origin, rotation) by the arm's FK.
    X2, R2 : (3), (3x3) the object frame.
    p_obj, C_obj : (3), (3x3) the contact point and contact frame from the object's chart.
    p_eff, C_eff : (3), (3x3) the same from the effector's chart (equal on a consistent
        state, opposite normals).
    """

    U: ca.SX
    p_arm: ca.SX
    R_arm: ca.SX
    X2: ca.SX
    R2: ca.SX
    p_obj: ca.SX
    C_obj: ca.SX
    p_eff: ca.SX
    C_eff: ca.SX


@dataclass(frozen=True, eq=False)
class Kinematics:
    """The kinematic block (SX in ``q, U, nu``; ``A``, ``A3`` are Jacobians in ``qd``).

    Attributes (shapes)
    -------------------
    contacts : two :class:`ContactFrames`
    qdot : (nq) ``S1 nu``; Udot : (10) ``S2 nu``
    S1 : (nq x nnu); S2 : (10 x nnu)
    A : (8 x nq) constraint matrix, ``A q' = 0``; A3 : (10 x nq) ``U' = A3 q'``
    """

    contacts: tuple[ContactFrames, ContactFrames]
    qdot: ca.SX
    Udot: ca.SX
    S1: ca.SX
    S2: ca.SX
    A: ca.SX
    A3: ca.SX


@dataclass(frozen=True, eq=False)
class Dynamics:
    """The dynamic block along the constrained motion (SX in ``x`` and ``tau``).

    Attributes (shapes)
    -------------------
    M : (nq x nq); V, G : (nq); E : (nq x ntau) input map
    S1dnu : (nq) ``S1' nu``; Meff : (nnu x nnu) ``S1^T M S1``
    f3 : (nnu); g3 : (nnu x ntau) ``nu' = f3 + g3 tau``; nud : (nnu) that ``nu'``
    qdd : (nq) ``q''``; lam : (8) contact forces
    kinetic, potential : scalars [J]
    """

    M: ca.SX
    V: ca.SX
    G: ca.SX
    E: ca.SX
    S1dnu: ca.SX
    Meff: ca.SX
    f3: ca.SX
    g3: ca.SX
    nud: ca.SX
    qdd: ca.SX
    lam: ca.SX
    kinetic: ca.SX
    potential: ca.SX
