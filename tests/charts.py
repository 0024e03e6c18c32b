"""Test charts with an off-diagonal metric and second fundamental form (L12 != 0).

None of the built-in surfaces has ``L12 = n . x_uv != 0`` and only the ellipsoid's chart is
not orthogonal, so these charts exercise the off-diagonal terms of the geometry and of the
contact kinematics (tests/test_geometry.py, tests/test_contact.py).
"""

from __future__ import annotations

import math

import casadi as ca

from casroll import Sphere, Surface

SADDLE_K = 0.8


def saddle(k=SADDLE_K):
    """The Monge patch ``(u, v, k u v)``: L12 = k / W != 0, the chart is not orthogonal."""
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    return Surface(ca.vertcat(u, v, k * u * v), u, v, "saddle")


def reparametrized(surface, name, a, b, c, d):
    """``surface`` in the chart ``(u, v) -> surface(a u + b v, c u + d v)`` (same body)."""
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    old, new = ca.vertcat(surface.u, surface.v), ca.vertcat(a * u + b * v, c * u + d * v)
    flip = (a * d - b * c < 0) != surface.flip_normal  # keep the normal outward
    return Surface(ca.substitute(surface.chart, old, new), u, v, name, flip_normal=flip)


def sheared_sphere(rho):
    """A sphere chart with ``v -> v + 0.7 u``: g12 = 0.7 g22, L12 = -g12 / rho != 0."""
    return reparametrized(Sphere(rho), "sheared_sphere", 1.0, 0.0, 0.7, 1.0)


ROTATION = 0.6


def rotated_sphere(rho):
    """A sphere chart rotated by ``ROTATION`` in the parameter plane (not orthogonal)."""
    c, s = math.cos(ROTATION), math.sin(ROTATION)
    return reparametrized(Sphere(rho), "rotated_sphere", c, -s, s, c)
