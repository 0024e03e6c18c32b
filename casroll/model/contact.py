"""Kinematics of one point contact between two smooth surfaces (Montana; paper Sec. III).

Body 1 is the effector, body 2 the object. The contact coordinates are

    U = [u1, v1, u2, v2, psi]        (5,)

with ``(u1, v1)`` the contact point in the chart of body 1's surface, ``(u2, v2)`` in the
chart of body 2's, and ``psi`` the angle of contact.

Frames and signs (see ``casroll.model.geometry`` for the per-surface frame ``[e1 e2 n]``)
-----------------------------------------------------------------------------------------
* ``c1``, ``c2``: the contact frames of body 1 and body 2 at the contact point. Their
  normals are opposite, so the map between them is a reflection in the tangent plane::

      c2_R_c1 = [[cos psi, -sin psi, 0], [-sin psi, -cos psi, 0], [0, 0, -1]]
      R_psi   = [[cos psi, -sin psi], [-sin psi, -cos psi]]         (det = -1)

  i.e. ``cos psi = e1_1 . e1_2`` and ``sin psi = -e1_1 . e2_2`` (unit tangents of the
  two charts, in a common frame).
* ``(V, omega)``: the velocity of the material point of body 1 at the contact relative to
  that of body 2, and the angular velocity of body 1 relative to body 2, both expressed in
  ``c2``. ``V_z = 0`` keeps the contact; rolling is ``V = 0``; no spin is ``omega_z = 0``.
* First order (paper eqs. 1-4, generalised to non-orthogonal charts with the triangular
  ``sqrtG = B``, ``H = B^-T L B^-1`` and the torsion form ``T``)::

      U1' = B1^-1 R_psi (H1~ + H2)^-1 [-(wy, -wx) - H2 (Vx, Vy)]
      U2' = B2^-1       (H1~ + H2)^-1 [-(wy, -wx) + H1~ (Vx, Vy)]
      psi' = T1 U1' + T2 U2' - wz,       H1~ = R_psi H1 R_psi

* Second order: ``U'' = dF/dU U' + dF/dw w'`` where ``F`` is the first-order map and
  ``w' = (V', omega')`` are the time derivatives of the *components* of ``(V, omega)`` in
  the moving frame ``c2``. This replaces the garbled eqs. (6)-(10) of the OCR.

The relative curvature ``H1~ + H2`` must be invertible: two conforming surfaces (a plane
on a plane, a ball in a socket of the same radius) cannot roll on a point contact.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca

from casroll.model.geometry import Surface, _inv2, check_name

__all__ = ["Contact", "R_psi", "RollingRates", "c2_R_c1"]


def R_psi(psi: ca.SX) -> ca.SX:
    """The 2x2 reflection ``[[cos, -sin], [-sin, -cos]]`` between the two tangent frames."""
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(-s, -c))


def c2_R_c1(psi: ca.SX) -> ca.SX:
    """Orientation (3x3) of contact frame ``c1`` in contact frame ``c2``."""
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(-s, -c, 0), ca.horzcat(0, 0, -1))


@dataclass(frozen=True, eq=False)
class RollingRates:
    """Pure rolling at one contact and its rates (:meth:`Contact.rolling_rates_sym`), SX.

    Shapes first; all components are in the object's contact frame ``c2``.

    Attributes
    ----------
    omega : (3) angular velocity of body 1 relative to body 2 (``omega_z = 0``).
    Udot : (5) the contact coordinates' rates.
    tangent : (2) the velocity of the contact point over either surface, ``B2 U2'``
        (``= R_psi B1 U1'``), along ``e1``, ``e2`` of ``c2``.
    omega_rate : (3) ``d omega / dt`` (of the components in ``c2``) along the motion at
        ``U1'' = 0``.
    frame_rate : (3) the angular velocity of ``c2`` relative to body 2: ``d c2 / dt =
        c2 [frame_rate]x`` (body 2's curvature form along ``tangent`` and its torsion).
    """

    omega: ca.SX
    Udot: ca.SX
    tangent: ca.SX
    omega_rate: ca.SX
    frame_rate: ca.SX


@dataclass(frozen=True, eq=False)
class Contact:
    """A point contact between ``effector`` (body 1) and ``obj`` (body 2).

    Parameters
    ----------
    effector, obj : Surface
        The two surfaces, each in its own body frame.
    name : str
        Prefix of the Function names.

    Attributes (named ``casadi.Function``; shapes in brackets)
    ----------------------------------------------------------
    first_order : ``(U[5], V[3], omega[3]) -> (Udot[5], Vz[1])``
    rolling : ``(U[5], omega_xy[2]) -> Udot[5]`` (V = 0, omega_z = 0)
    rolling_from_effector : ``(U[5], U1dot[2]) -> (omega[3], Udot[5])`` (paper eq. 47)
    second_order : ``(U, V, omega, Vdot, omegadot) -> Uddot[5]``
    rolling_second_order : ``(U, omega_xy, omegadot_xy) -> Uddot[5]``
    """

    effector: Surface
    obj: Surface
    name: str = "contact"

    def __post_init__(self) -> None:
        check_name(self.name, "Contact")
        for label, s in (("effector", self.effector), ("obj", self.obj)):
            if not isinstance(s, Surface):
                raise ValueError(f"Contact: {label} must be a casroll Surface, got {s!r}")

    # ------------------------------------------------------------------ symbolic maps
    def first_order_sym(self, U: ca.SX, V: ca.SX, omega: ca.SX) -> tuple[ca.SX, ca.SX]:
        """SX expressions ``(Udot, Vz)`` of the first-order kinematics (see module doc)."""
        g1 = self.effector.symbolic(U[0], U[1])
        g2 = self.obj.symbolic(U[2], U[3])
        Rp = R_psi(U[4])
        H1t = Rp @ g1["H"] @ Rp
        Kinv = _inv2(H1t + g2["H"])
        w = ca.vertcat(omega[1], -omega[0])
        Vt = V[0:2]
        U1d = _inv2(g1["sqrtG"]) @ Rp @ Kinv @ (-w - g2["H"] @ Vt)
        U2d = _inv2(g2["sqrtG"]) @ Kinv @ (-w + H1t @ Vt)
        psid = g1["T"] @ U1d + g2["T"] @ U2d - omega[2]
        return ca.vertcat(U1d, U2d, psid), V[2]

    def rolling_from_effector_sym(self, U: ca.SX, U1dot: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Pure rolling parametrised by the effector contact rate ``U1dot`` (eq. 47).

        Returns ``(omega, Udot)``: the relative angular velocity of body 1 w.r.t. body 2 in
        ``c2`` (with ``omega_z = 0``) and the full contact-coordinate rate.
        """
        g1 = self.effector.symbolic(U[0], U[1])
        g2 = self.obj.symbolic(U[2], U[3])
        Rp = R_psi(U[4])
        H1t = Rp @ g1["H"] @ Rp
        tang = Rp @ g1["sqrtG"] @ U1dot  # contact-point velocity on body 1, in c2
        w = -(H1t + g2["H"]) @ tang  # = (omega_y, -omega_x)
        omega = ca.vertcat(-w[1], w[0], 0)
        U2d = _inv2(g2["sqrtG"]) @ tang
        psid = g1["T"] @ U1dot + g2["T"] @ U2d
        return omega, ca.vertcat(U1dot, U2d, psid)

    def rolling_rates_sym(self, U: ca.SX, U1dot: ca.SX, closed_form: bool = False) -> RollingRates:
        """Pure rolling given ``U1dot`` and its first-order rates at ``U1dot' = 0``.

        The quantities of :meth:`rolling_from_effector_sym` and, in closed form from the
        two charts (no differentiation of the kinematics), how they change along the
        motion they define: ``omega_rate`` (the rates of the components of ``omega`` in
        ``c2`` when ``U1''`` = 0) and ``frame_rate`` (the angular velocity of ``c2``
        relative to body 2, in ``c2``). See :class:`RollingRates`. ``closed_form``: the
        surfaces' closed forms where they have them (:meth:`Surface.symbolic`).
        """
        g1 = self.effector.symbolic(U[0], U[1], closed_form)
        g2 = self.obj.symbolic(U[2], U[3], closed_form)
        psi = U[4]
        Rp = R_psi(psi)
        H1, B1, H2 = g1["H"], g1["sqrtG"], g2["H"]
        H1t = Rp @ H1 @ Rp
        K = H1t + H2
        tang = Rp @ B1 @ U1dot  # contact-point velocity on both bodies, in c2
        w = -K @ tang  # = (omega_y, -omega_x)
        U2d = _inv2(g2["sqrtG"]) @ tang
        spin2 = g2["T"] @ U2d  # rotation rate of c2 about n on body 2's chart
        psid = g1["T"] @ U1dot + spin2
        # Rates along (U1', U2', psi'): dR_psi/dpsi = [[-s, -c], [-c, s]]; the charts'
        # H and B change by their (u, v) derivatives along the contact's motion.
        c, s = ca.cos(psi), ca.sin(psi)
        dRp = psid * ca.vertcat(ca.horzcat(-s, -c), ca.horzcat(-c, s))
        d1 = self.effector.rates_symbolic(U[0], U[1], U1dot[0], U1dot[1])
        d2 = self.obj.rates_symbolic(U[2], U[3], U2d[0], U2d[1])
        dK = dRp @ H1 @ Rp + Rp @ d1["H"] @ Rp + Rp @ H1 @ dRp + d2["H"]
        dtang = (dRp @ B1 + Rp @ d1["sqrtG"]) @ U1dot
        dw = -dK @ tang - K @ dtang
        H2t = H2 @ tang  # n . d(e_i)/dt on body 2: the normal's tilt rate
        return RollingRates(
            omega=ca.vertcat(-w[1], w[0], 0),
            Udot=ca.vertcat(U1dot, U2d, psid),
            tangent=tang,
            omega_rate=ca.vertcat(-dw[1], dw[0], 0),
            frame_rate=ca.vertcat(H2t[1], -H2t[0], spin2),
        )

    # ------------------------------------------------------------------ Functions
    @cached_property
    def _U(self) -> ca.SX:
        return ca.SX.sym("U", 5)

    @cached_property
    def first_order(self) -> ca.Function:
        """``(U, V, omega) -> (Udot, Vz)``: general first-order kinematics (eqs. 1-4)."""
        U, V, w = self._U, ca.SX.sym("V", 3), ca.SX.sym("omega", 3)
        Ud, Vz = self.first_order_sym(U, V, w)
        return ca.Function(
            f"{self.name}_first_order",
            [U, V, w],
            [Ud, Vz],
            ["U", "V", "omega"],
            ["Udot", "Vz"],
        )

    @cached_property
    def rolling(self) -> ca.Function:
        """``(U, omega_xy) -> Udot``: pure rolling (V = 0, omega_z = 0)."""
        U, wxy = self._U, ca.SX.sym("omega_xy", 2)
        Ud, _ = self.first_order_sym(U, ca.SX.zeros(3), ca.vertcat(wxy, 0))
        return ca.Function(f"{self.name}_rolling", [U, wxy], [Ud], ["U", "omega_xy"], ["Udot"])

    @cached_property
    def rolling_from_effector(self) -> ca.Function:
        """``(U, U1dot) -> (omega, Udot)``: pure rolling given the effector contact rate."""
        U, U1d = self._U, ca.SX.sym("U1dot", 2)
        w, Ud = self.rolling_from_effector_sym(U, U1d)
        return ca.Function(
            f"{self.name}_rolling_from_effector",
            [U, U1d],
            [w, Ud],
            ["U", "U1dot"],
            ["omega", "Udot"],
        )

    @cached_property
    def second_order(self) -> ca.Function:
        """``(U, V, omega, Vdot, omegadot) -> Uddot`` by differentiating the first order.

        ``Vdot`` and ``omegadot`` are the rates of the components of ``V`` and ``omega``
        in the moving contact frame ``c2``.
        """
        U, V, w = self._U, ca.SX.sym("V", 3), ca.SX.sym("omega", 3)
        Vd, wd = ca.SX.sym("Vdot", 3), ca.SX.sym("omegadot", 3)
        Ud, _ = self.first_order_sym(U, V, w)
        Udd = ca.jtimes(Ud, ca.vertcat(U, V, w), ca.vertcat(Ud, Vd, wd))
        return ca.Function(
            f"{self.name}_second_order",
            [U, V, w, Vd, wd],
            [Udd],
            ["U", "V", "omega", "Vdot", "omegadot"],
            ["Uddot"],
        )

    @cached_property
    def rolling_second_order(self) -> ca.Function:
        """``(U, omega_xy, omegadot_xy) -> Uddot``: second order of pure rolling."""
        U, wxy, wdxy = self._U, ca.SX.sym("omega_xy", 2), ca.SX.sym("omegadot_xy", 2)
        Ud, _ = self.first_order_sym(U, ca.SX.zeros(3), ca.vertcat(wxy, 0))
        Udd = ca.jtimes(Ud, ca.vertcat(U, wxy), ca.vertcat(Ud, wdxy))
        return ca.Function(
            f"{self.name}_rolling_second_order",
            [U, wxy, wdxy],
            [Udd],
            ["U", "omega_xy", "omegadot_xy"],
            ["Uddot"],
        )

    @cached_property
    def relative_curvature_det(self) -> ca.Function:
        """``U -> det(H1~ + H2)``: zero where the surfaces conform and rolling is undefined."""
        U = self._U
        g1 = self.effector.symbolic(U[0], U[1])
        g2 = self.obj.symbolic(U[2], U[3])
        Rp = R_psi(U[4])
        K = Rp @ g1["H"] @ Rp + g2["H"]
        return ca.Function(f"{self.name}_relative_curvature_det", [U], [ca.det(K)], ["U"], ["det"])
