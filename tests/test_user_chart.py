"""An object chart from text (casroll.model.user_chart, [model.object] in a config).

Checked against independent references: the built-in Sphere / Ellipsoid (the same
quantities from their own constructors), the closed-form inertias of RigidBody
(ball, ellipsoid, torus; the parallel-axis shift of an off-centre ball; a rotated
ellipsoid's products of inertia), a solid of revolution integrated by scipy along its
axis (the egg example), and a simulation with the built-in surface.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from casroll.base.errors import ConfigError
from casroll.model.geometry import Ellipsoid, Sphere
from casroll.model.identity import model_hash
from casroll.model.rigid import RigidBody
from casroll.model.user_chart import UserChart, parse_expression, solid_body, solid_moments
from casroll.scenario.config import build_system, load_config, object_chart

ROOT = Path(__file__).resolve().parents[1]
EGG = ROOT / "examples" / "egg_object.toml"
SPHERE = ("r*sin(u)*cos(v)", "r*sin(u)*sin(v)", "r*cos(u)")
ELLIPSOID = ("a*sin(u)*cos(v)", "b*sin(u)*sin(v)", "c*cos(u)")
DOMAIN = [[0, "pi"], ["-pi", "pi"]]
POINTS = [(0.4, 0.3), (1.2, -2.0), (math.pi / 2, math.pi / 2), (2.5, 2.9), (1.9, -0.7)]
FORMS = {
    "metric": ("G", "sqrtG"),
    "second_form": ("L", "H"),
    "torsion": ("T",),
    "christoffel": ("Gamma1", "Gamma2"),
    "curvature": ("gauss", "mean"),
    "frame": ("frame",),
}


def _chart_toml(tmp_path: Path, chart, params: dict, extra: str = "", name="obj.toml") -> Path:
    lines = ["[model.object]", "chart = [" + ", ".join(f'"{c}"' for c in chart) + "]"]
    lines.append("parameters = {" + ", ".join(f"{k} = {v!r}" for k, v in params.items()) + "}")
    lines.append('domain = [[0, "pi"], ["-pi", "pi"]]')
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n" + extra)
    return p


@pytest.mark.parametrize(
    "chart, params, builtin",
    [
        (SPHERE, {"r": 0.1}, Sphere(0.1)),
        (ELLIPSOID, {"a": 0.1, "b": 0.08, "c": 0.06}, Ellipsoid(0.1, 0.08, 0.06)),
    ],
    ids=["sphere", "ellipsoid"],
)
def test_expression_reproduces_the_builtin_forms(chart, params, builtin):
    s = UserChart(chart, params, DOMAIN).surface
    worst = 0.0
    for u, v in POINTS:
        for fn, outs in FORMS.items():
            got = getattr(s, fn)(u, v)
            ref = getattr(builtin, fn)(u, v)
            got, ref = (got, ref) if len(outs) > 1 else ((got,), (ref,))
            for a, b in zip(got, ref, strict=True):
                a, b = np.array(a, float), np.array(b, float)
                worst = max(worst, float(np.abs(a - b).max() / (1 + np.abs(b).max())))
        hd = np.array(s.rates(u, v, 0.3, -0.8)[1], float)  # sqrtG's rate: third derivatives
        assert np.allclose(hd, np.array(builtin.rates(u, v, 0.3, -0.8)[1]), atol=1e-12, rtol=0)
    assert worst <= 1e-12


@pytest.mark.parametrize(
    "chart, params, domain, ref",
    [
        (SPHERE, {"r": 0.1}, DOMAIN, RigidBody.solid_sphere(2.0, 0.1)),
        (ELLIPSOID, {"a": 0.1, "b": 0.08, "c": 0.06}, DOMAIN,
         RigidBody.solid_ellipsoid(2.0, 0.1, 0.08, 0.06)),
        (("(R + r*cos(v))*cos(u)", "(R + r*cos(v))*sin(u)", "r*sin(v)"), {"R": 0.1, "r": 0.03},
         [["-pi", "pi"], ["-pi", "pi"]], RigidBody.solid_torus(2.0, 0.1, 0.03)),
    ],
    ids=["ball", "ellipsoid", "torus"],
)  # fmt: skip
def test_solid_inertia_equals_the_closed_forms(chart, params, domain, ref):
    body = solid_body(UserChart(chart, params, domain), 2.0)
    I, Iref = np.array(body.inertia), np.array(ref.inertia)
    assert np.abs(I - Iref).max() <= 1e-12 * np.abs(Iref).max()
    assert np.abs(body.com).max() <= 1e-15


def test_an_off_centre_ball_and_a_turned_ellipsoid():
    """Centre of mass and products of inertia: a ball centred at c has its COM at c and
    2/5 m r^2 about it; an ellipsoid turned by 0.4 rad about z has R diag R^T."""
    c = (0.01, -0.02, 0.03)
    ball = UserChart(
        ("x0 + r*sin(u)*cos(v)", "y0 + r*sin(u)*sin(v)", "z0 + r*cos(u)"),
        {"r": 0.1, "x0": c[0], "y0": c[1], "z0": c[2]},
        DOMAIN,
    )
    b = solid_body(ball, 1.5)
    assert np.allclose(b.com, c, atol=1e-15, rtol=1e-12)
    assert np.allclose(b.inertia, RigidBody.solid_sphere(1.5, 0.1).inertia, rtol=1e-12, atol=0)
    th = 0.4
    turned = UserChart(
        (
            "cos(t)*a*sin(u)*cos(v) - sin(t)*b*sin(u)*sin(v)",
            "sin(t)*a*sin(u)*cos(v) + cos(t)*b*sin(u)*sin(v)",
            "c*cos(u)",
        ),
        {"a": 0.1, "b": 0.05, "c": 0.07, "t": th},
        DOMAIN,
    )
    R = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]])
    ref = R @ np.array(RigidBody.solid_ellipsoid(1.0, 0.1, 0.05, 0.07).inertia) @ R.T
    got = np.array(solid_body(turned, 1.0).inertia)
    assert abs(ref[0, 1]) > 1e-4  # a real product of inertia
    assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()


def test_the_egg_example_against_a_solid_of_revolution():
    """examples/egg_object.toml: volume, centroid and inertia against scipy's integrals of
    the discs along the axis (rho(u) = a (1 - k cos u) sin u at z = c cos u)."""
    quad = pytest.importorskip("scipy.integrate").quad
    cfg = load_config(EGG)
    chart = object_chart(cfg["model"])
    m = solid_moments(chart.surface, chart.domain)
    p = chart.parameters
    a, c, k = p["a"], p["c"], p["k"]

    def rho(u):
        return a * (1 - k * math.cos(u)) * math.sin(u)

    def q(f):
        return quad(lambda u: f(u) * c * math.sin(u), 0, math.pi, epsabs=0, epsrel=1e-13)[0]

    V = q(lambda u: math.pi * rho(u) ** 2)
    zc = q(lambda u: math.pi * rho(u) ** 2 * c * math.cos(u)) / V
    mass = cfg["model"]["object_mass"]
    Izz = q(lambda u: math.pi * rho(u) ** 4 / 2) * mass / V
    Ixx = (
        q(lambda u: math.pi * rho(u) ** 4 / 4 + math.pi * rho(u) ** 2 * (c * math.cos(u)) ** 2)
        * mass
        / V
        - mass * zc**2
    )
    assert m.volume == pytest.approx(V, rel=1e-12)
    body = build_system(cfg).obj_body
    assert body.com[2] == pytest.approx(zc, rel=1e-11)
    assert body.com[0] == body.com[1] == 0.0
    assert np.allclose(np.diag(body.inertia), [Ixx, Ixx, Izz], rtol=1e-12, atol=0)


def test_not_closed_inward_or_without_domain_asks_for_the_inertia(tmp_path):
    half = UserChart(SPHERE, {"r": 0.1}, [[0, "pi/2"], ["-pi", "pi"]], where="model.object")
    with pytest.raises(ValueError, match=r"only of a closed surface.*u = 1.5708.*object_inertia"):
        solid_body(half, 1.0)
    inward = UserChart(SPHERE, {"r": 0.1}, DOMAIN, flip_normal=True, where="model.object")
    with pytest.raises(ValueError, match=r"points into the solid.*flip_normal"):
        solid_body(inward, 1.0)
    with pytest.raises(ValueError, match=r"a domain .* is needed"):
        solid_body(UserChart(SPHERE, {"r": 0.1}, where="model.object"), 1.0)
    # An open chart with the inertia given is fine (a mass from the user).
    p = _chart_toml(tmp_path, SPHERE, {"r": 0.1})
    cfg = load_config(p, ['model.object.domain=[[0, 1.5707963267948966], ["-pi", "pi"]]',
                          "model.object_inertia=[0.01, 0.01, 0.01]"])  # fmt: skip
    assert np.allclose(build_system(cfg).obj_body.inertia, 0.01 * np.eye(3))
    with pytest.raises(ConfigError, match="only of a closed surface"):
        load_config(p, ["model.object.domain=[[0, 1.5707963267948966], [-3.2, 3.2]]"])


BAD = [
    ("a.real*u", "model.object.chart[0]: 'a.real*u': attribute access"),
    ("__import__('os')", "a call of '__import__' is not allowed"),
    ("open(u)", "a call of 'open' is not allowed; call only the functions sin"),
    ("sin(u", "is not an expression"),
    ("w*sin(u)", "unknown name 'w'; use u, v, r, pi, e, or declare 'w'"),
    ("r^2*u", "for a power write **"),
    ("sin(u)[0]", "indexing"),
    ("(lambda: u)()", "a call of 'lambda: u'"),
    ("sin(u, v)", "takes 1"),
    ("sqrt(u=1)", "keyword argument"),
    ("u if v else 1", "a conditional expression"),
    ("'text'", "the constant 'text'"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[b[0] for b in BAD])
def test_bad_expressions_one_line_naming_the_key(tmp_path, text, message):
    p = _chart_toml(tmp_path, (text, SPHERE[1], SPHERE[2]), {"r": 0.1})
    with pytest.raises(ConfigError, match=re.escape(message)) as err:
        load_config(p)
    assert "\n" not in str(err.value) and str(err.value).startswith("model.object")


def test_other_bad_tables(tmp_path):
    p = _chart_toml(tmp_path, SPHERE, {"r": 0.1})
    for override, message in [
        ("model.object.parameters.r=nan", "model.object.parameters.r must be a finite number"),
        ("model.object.parameters.sin=1.0", "'sin' cannot be a parameter name"),
        ("model.object.colour=1", "unknown key model.object.colour; valid keys: chart"),
        ("model.object.domain=[[1, 0], [0, 1]]", "the u range needs u0 < u1"),
        ('model.object.domain=[[0, "u"], [0, 1]]', r"domain\[0\]\[1\]: 'u': unknown name 'u'"),
        ('model.object.chart=["u", "v"]', "must be three expressions"),
        ('model.object.chart=["u", "1", "u*u"]', "does not depend on v"),
    ]:
        with pytest.raises(ConfigError, match=message):
            load_config(p, [override])
    # Singular at the tasks' start: u as latitude puts a pole at u = pi/2.
    lat = ("r*cos(u)*cos(v)", "r*cos(u)*sin(v)", "r*sin(u)")
    q = _chart_toml(tmp_path, lat, {"r": 0.1}, name="lat.toml")
    with pytest.raises(ConfigError, match=r"singular chart at \(u, v\) = \(1.5708, 1.5708\).*"
                       r"tasks start contact 1"):  # fmt: skip
        load_config(q)
    no_task = load_config(q, ["model.object_inertia=[0.008, 0.008, 0.008]"], tasks=())
    assert object_chart(no_task["model"]) is not None  # no task: no start to be regular at
    # NaN at the start: the square root of a negative number there.
    nan = ("sqrt(u - 2)*sin(u)*cos(v)", SPHERE[1], SPHERE[2])
    with pytest.raises(ConfigError, match=r"not defined at \(u, v\) = \(1.5708.*not finite"):
        load_config(_chart_toml(tmp_path, nan, {"r": 0.1}, name="nan.toml"))
    assert parse_expression("2*pi", {}, "x").is_constant()


def test_overrides_and_identity(tmp_path):
    p = _chart_toml(tmp_path, SPHERE, {"r": 0.1})
    a = build_system(load_config(p))
    b = build_system(load_config(p, ["model.object.parameters.r=0.12"]))
    assert b.obj_body.inertia[0][0] == pytest.approx(0.4 * 2.0 * 0.12**2, rel=1e-12)
    assert model_hash(a) != model_hash(b)  # the chart's numbers are part of the model
    assert model_hash(a) == model_hash(build_system(load_config(p)))
    assert load_config(p, ["model.object=sphere"])["model"]["object"] == "sphere"


def test_simulation_equals_the_builtin_run(tmp_path):
    """The centering task on the sphere written as an expression against Sphere(0.1):
    the same states, forces and torques (0.5 s, the SX VM)."""
    from casroll.cli.jobs import simulate_task

    over = ["simulate.T=0.5", "simulate.compiled=no"]
    p = _chart_toml(tmp_path, SPHERE, {"r": 0.1})
    runs = []
    for cfg, name in ((load_config(p, over), "chart"), (load_config(None, over), "builtin")):
        out = tmp_path / name
        out.mkdir()
        simulate_task(cfg, "centering", out, figures=False, animation=False)
        runs.append(np.load(out / "centering.npz"))
    a, b = runs
    for key in ("x", "tau", "lam"):
        assert np.abs(a[key] - b[key]).max() <= 1e-12 * np.abs(b[key]).max(), key


def test_cli_bad_chart_exits_2_and_writes_nothing(tmp_path):
    p = _chart_toml(tmp_path, ("os.system(u)", SPHERE[1], SPHERE[2]), {"r": 0.1})
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "casroll", "simulate", "centering", "--config", str(p),
         "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "model.object.chart[0]" in lines[0]
    assert "a call of 'os.system' is not allowed" in lines[0] and not out.exists()


def test_crosscheck_takes_the_chart_as_the_builtins_primitive(tmp_path):
    """MuJoCo's geom for a chart written as a sphere or an ellipsoid is that primitive
    (semi-axes fitted at the chart's points, then checked); the egg is no quadric and
    becomes a mesh. A cross-check of the sphere chart's run equals the built-in's."""
    pytest.importorskip("mujoco")
    from casroll.cli.jobs import simulate_task
    from casroll.crosscheck.job import crosscheck
    from casroll.crosscheck.scene import geom_for
    from casroll.io.recording import load_recording

    uv = np.array([[1.5, 1.4], [1.7, 1.8]])
    g = geom_for(UserChart(SPHERE, {"r": 0.1}, DOMAIN).surface, uv, "the object")
    assert g.kind == "sphere" and g.size[0] == pytest.approx(0.1, rel=1e-14)
    e = UserChart(ELLIPSOID, {"a": 0.12, "b": 0.1, "c": 0.09}, DOMAIN).surface
    g = geom_for(e, uv, "the object")
    assert g.kind == "ellipsoid" and np.allclose(g.size, (0.12, 0.1, 0.09), rtol=1e-12)
    egg = object_chart(load_config(EGG)["model"]).surface
    assert geom_for(egg, uv, "the object").kind == "mesh"
    over = ["simulate.T=0.2", "simulate.compiled=no"]
    p = _chart_toml(tmp_path, SPHERE, {"r": 0.1})
    series = []
    for cfg, name in ((load_config(p, over), "chart"), (load_config(None, over), "builtin")):
        out = tmp_path / name
        out.mkdir()
        simulate_task(cfg, "grasp_adaptation", out, figures=False, animation=False)
        rec = load_recording(out / "grasp_adaptation.npz")
        _, cmp = crosscheck(build_system(cfg), rec)
        assert cmp.summary["status"] == "agrees"
        series.append(cmp.series)
    a, b = series
    assert np.abs(a["object_position_error_m"] - b["object_position_error_m"]).max() < 1e-12
    assert np.nanmax(np.abs(a["lambda_mujoco"] - b["lambda_mujoco"])) < 1e-8
