"""Trust, second round: the model's inputs (URDF arms, rigid bodies, charts) and the gain
preflight on overdamped gains.

Independent references: the second-moment matrix of a mass distribution (``S = tr(I)/2 -
I`` must be positive semidefinite, which is the triangle inequality of the principal
moments), hand-made URDFs with one fault each, a payload's terms built from the bare arm's
kinematics (``m Jc^T Jc + Jw^T I_w Jw`` and its Newton-Euler bias and gravity), and the
closed-form poles ``s = -wn (zeta +- sqrt(zeta^2 - 1))`` of an overdamped pair with RK4's
real-axis stability limit (a root of ``R(z) = 1``) and the held loop's Jury conditions.
"""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from cli_run import assert_clean_error, run_cli
from numpy.testing import assert_allclose

from casroll.arms.joint import JointArm
from casroll.arms.urdf import URDFArm, URDFError, data_file
from casroll.control import preflight
from casroll.control.law import Gains, Tracker
from casroll.control.preflight import rk4_gain_check, zoh_gain_check
from casroll.model.geometry import Surface
from casroll.model.rigid import RigidBody, check_inertia, rot_rpy
from casroll.model.system import paper_system
from casroll.scenario.config import ConfigError, load_config
from casroll.scenario.tasks import centering_task

G0 = (0.0, 0.0, -9.81)


# ---------------------------------------------------------------------- (9) one inertia rule
def _random_tensor(rng) -> tuple[np.ndarray, np.ndarray]:
    """A symmetric tensor with random positive principal moments in random axes."""
    e = rng.uniform(0.05, 1.0, 3)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q @ np.diag(e) @ Q.T, e


def _is_a_mass_distribution(I: np.ndarray) -> bool:
    """A tensor of some mass distribution: its second-moment matrix ``S = int r r^T dm
    = tr(I)/2 - I`` is positive semidefinite (checked here by a Cholesky factorisation
    of ``S`` shifted by round-off), and ``I`` is positive definite."""
    S = 0.5 * np.trace(I) * np.eye(3) - I
    try:
        np.linalg.cholesky(S + 1e-12 * np.trace(I) * np.eye(3))
        np.linalg.cholesky(I)
    except np.linalg.LinAlgError:
        return False
    return True


def test_rigid_body_takes_exactly_the_tensors_of_mass_distributions():
    """RigidBody accepts a tensor iff it is the inertia of a mass distribution (the
    second-moment criterion), over random tensors in random axes on both sides of the
    boundary. Before the fix RigidBody accepted every positive definite tensor (here 0.5 of
    them impossible)."""
    rng = np.random.default_rng(7)
    verdicts = []
    for _ in range(400):
        I, e = _random_tensor(rng)
        e = np.sort(e)
        if abs(e[0] + e[1] - e[2]) < 1e-6:  # too close to the boundary to call
            continue
        possible = _is_a_mass_distribution(I)
        verdicts.append(possible)
        if possible:
            RigidBody(1.0, I)
        else:
            with pytest.raises(ValueError, match=r"RigidBody: inertia .*mass distribution"):
                RigidBody(1.0, I)
    assert 0.2 < np.mean(verdicts) < 0.8  # both sides exercised


def test_the_boundary_is_a_thin_plate_and_round_off_only():
    """A plate of zero thickness has Izz = Ixx + Iyy exactly: accepted; 1e-9 beyond it is
    no body: refused, by RigidBody, the config and the URDF reader alike (one rule)."""
    plate = RigidBody.box(2.0, 0.3, 0.2, 0.0)
    I = np.array(plate.inertia)
    assert I[2, 2] == pytest.approx(I[0, 0] + I[1, 1], rel=1e-15)
    over = np.diag([1.0, 1.0, 2.0 * (1 + 1e-9)])
    with pytest.raises(ValueError, match="mass distribution"):
        RigidBody(1.0, over)
    with pytest.raises(ValueError, match="mass distribution"):
        check_inertia(over, "x")
    cfg = load_config(overrides=["model.object_inertia=[1.0, 1.0, 2.0]"])
    assert cfg["model"]["object_inertia"] == [1.0, 1.0, 2.0]
    with pytest.raises(ConfigError, match=r"model.object_inertia must be moments a mass"):
        load_config(overrides=["model.object_inertia=[1.0, 1.0, 2.000000002]"])
    with pytest.raises(ConfigError, match=r"model.effector_inertia must be moments a mass"):
        load_config(overrides=["model.effector_inertia=[0.001, 0.003, 0.001]"])


def test_rigid_body_refuses_what_the_cli_refuses():
    """Before the fix: RigidBody(1, diag(1, 1, 3)) was accepted (the CLI refused it)."""
    with pytest.raises(ValueError, match=r"1 \+ 1 < 3.*closed forms RigidBody\.box"):
        RigidBody(1.0, np.diag([1.0, 1.0, 3.0]))
    with pytest.raises(ValueError, match="symmetric"):
        RigidBody(1.0, ((1.0, 0.2, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    with pytest.raises(ValueError, match="positive definite"):
        RigidBody(1.0, np.diag([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="finite"):
        RigidBody(1.0, np.diag([1.0, math.nan, 1.0]))
    with pytest.raises(ValueError, match="com must be a finite 3-vector"):
        RigidBody(1.0, com=(0.0, math.inf, 0.0))
    for make in (
        lambda: RigidBody.solid_sphere(1.0, 0.1),
        lambda: RigidBody.solid_ellipsoid(1.0, 0.1, 0.2, 0.05),
        lambda: RigidBody.solid_torus(1.0, 0.3, 0.1),
        lambda: RigidBody.solid_cylinder(1.0, 0.1, 0.5),
        lambda: RigidBody.box(1.0, 0.2, 0.2, 0.01),
    ):
        assert _is_a_mass_distribution(np.array(make().inertia))


def test_cli_impossible_inertia_exits_2_with_one_line(tmp_path):
    out = tmp_path / "run"
    p = run_cli(
        ["simulate", "centering", "--set", "model.effector_inertia=[0.01, 0.01, 0.05]"]
        + ["--out", out, "-q"],
        tmp_path,
    )
    assert p.returncode == 2, p.stderr
    line = assert_clean_error(
        " ".join(p.stderr.split()).replace(" casroll: error:", "\ncasroll: error:"),
        "model.effector_inertia must be moments a mass distribution can have",
        "0.01 + 0.01 < 0.05",
    )
    assert "or [] to derive them" in line
    assert not out.exists()


# ---------------------------------------------------------------------- (5), (18) URDF input
def _puma_urdf(tmp_path: Path, edit=None, name: str = "arm.urdf") -> Path:
    """JointArm.puma_like() written as a URDF (links link1..link6 under base, joints
    joint1..joint6), optionally edited by ``edit(text) -> text``."""
    text = JointArm.puma_like().to_urdf()
    if edit is not None:
        new = edit(text)
        assert new != text, "the edit did not apply"
        text = new
    f = tmp_path / name
    f.write_text(text)
    return f


def _sub1(pattern: str, repl: str):
    return lambda t: re.sub(pattern, repl, t, count=1, flags=re.S)


def _arm(f: Path, **kw) -> URDFArm:
    return URDFArm(f, "link6", root="base", **kw)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            _sub1(r'<mass value="[^"]*"', '<mass value="-5.0"'),
            r"link 'link1': mass -5\.0 kg must be a positive finite number",
        ),
        (
            _sub1(r'<mass value="[^"]*"', '<mass value="nan"'),
            r"link 'link1': mass nan kg must be a positive finite number",
        ),
        (
            _sub1(r'<mass value="[^"]*"', '<mass value="heavy"'),
            r"link 'link1': <mass value='heavy'> is not a number",
        ),
        (
            _sub1(r'<mass value="[^"]*"/>', ""),
            r"link 'link1': <inertial> has no <mass value=\.\.\.>",
        ),
        (
            _sub1(r'ixx="[^"]*"', 'ixx="-0.5"'),
            r"link 'link1': <inertia> .*must be positive definite .*ixx=-0\.5",
        ),
        (
            _sub1(r'izz="[^"]*"', 'izz="50.0"'),
            r"link 'link1': <inertia> .*must be moments a mass distribution can have",
        ),
        (
            _sub1(r'ixy="[^"]*"', 'ixy="1.0"'),  # an off-diagonal entry too large
            r"link 'link1': <inertia> .*must be positive definite",
        ),
        (
            _sub1(r' iyz="[^"]*"', ""),
            r"link 'link1': <inertial> needs <inertia ixx= .*missing: iyz",
        ),
        (
            _sub1(r'izz="[^"]*"', 'izz="inf"'),
            r"link 'link1': <inertia> .*must be a finite 3x3 matrix",
        ),
        (
            _sub1(r'<mass value="[^"]*"', '<mass value="0.0"'),
            r"link 'link1': mass 0 with a nonzero <inertia>",
        ),
        (
            _sub1(
                r'(<link name="link2">\s*<inertial>\s*)<origin xyz="[^"]*"',
                r'\1<origin xyz="0 nan 0"',
            ),
            r"link 'link2': <inertial> <origin>: every number must be finite",
        ),
    ],
    ids=[
        "negative-mass",
        "nan-mass",
        "mass-not-a-number",
        "no-mass",
        "negative-ixx",
        "triangle",
        "large-ixy",
        "no-iyz",
        "inf-izz",
        "zero-mass-with-inertia",
        "nan-inertial-origin",
    ],
)
def test_urdf_inertials_no_body_can_have_are_refused_naming_file_and_link(tmp_path, edit, match):
    """Before the fix these were accepted: a negative, NaN or zero mass dropped the link's
    inertial (the link became massless), a negative or impossible inertia was simulated."""
    f = _puma_urdf(tmp_path, edit)
    with pytest.raises(URDFError, match=match) as err:
        _arm(f)
    msg = str(err.value)
    assert msg.startswith(f"URDF file {f}:") and "\n" not in msg


def test_urdf_massless_frames_and_links_off_the_chain(tmp_path):
    """A massless frame (mass 0, zero inertia; the UR5's tool0) is no error; a link off
    the chain is not modelled and not read (a broken inertial there changes nothing)."""
    ur5 = URDFArm(data_file("ur5_robot.urdf"), "tool0")
    tool0 = re.search(r'<link name="tool0"\s*/>|<link name="tool0">\s*</link>', ur5.reduced_urdf)
    assert tool0, "tool0 (mass 0) is kept as a link without an inertial"

    def add_broken_side_link(t):
        side = (
            '  <link name="side"><inertial><mass value="-3"/>'
            '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="9"/></inertial></link>\n'
            '  <joint name="side_joint" type="fixed"><parent link="link2"/>'
            '<child link="side"/></joint>\n'
        )
        return t.replace("</robot>", side + "</robot>")

    clean = _arm(_puma_urdf(tmp_path))
    side = _arm(_puma_urdf(tmp_path, add_broken_side_link, "side.urdf"))
    assert " ".join(side.reduced_urdf.split()) == " ".join(clean.reduced_urdf.split())


@pytest.mark.parametrize(
    ("edit", "kw", "match"),
    [
        (  # a link named by a joint but not declared: was a raw KeyError 'link3'
            _sub1(r'  <link name="link3">.*?</link>\n', ""),
            {},
            r"joint 'joint4' names the parent link 'link3', which the file does not declare; "
            r"add <link name='link3'>",
        ),
        (  # lower > upper: was accepted, then IPOPT failed inside the IK
            _sub1(r'lower="-10" upper="10"', 'lower="10" upper="-10"'),
            {},
            r"joint 'joint1' <limit>: the lower limit 10 rad is above the upper limit -10 rad, "
            r"so joint 'joint1' cannot move; give lower < upper \(swap them if reversed\)",
        ),
        (
            _sub1(r'lower="-10" upper="10"', 'lower="0.5" upper="0.5"'),
            {},
            r"joint 'joint1' <limit>: the lower limit 0.5 rad equals the upper limit 0.5 rad",
        ),
        (
            _sub1(r'lower="-10"', 'lower="nan"'),
            {},
            r"joint 'joint1' <limit>: the limits must be numbers, got \(nan, 10.0\)",
        ),
        (
            _sub1(r'lower="-10"', 'lower="low"'),
            {},
            r"joint 'joint1': <limit lower='low'> is not a number; give it in rad",
        ),
        (
            _sub1(r'effort="1000"', 'effort="-1"'),
            {},
            r"joint 'joint1': <limit effort=-1.0> must be a finite torque limit >= 0",
        ),
        (
            _sub1(r'<origin xyz="0\.0 0\.0 0\.0" rpy="0 0 0"/>', '<origin xyz="nan 0 0"/>'),
            {},
            r"joint 'joint1' <origin>: every number must be finite",
        ),
        (  # two parents for one link
            lambda t: t.replace(
                "</robot>",
                '  <joint name="extra" type="fixed"><parent link="base"/>'
                '<child link="link4"/></joint>\n</robot>',
            ),
            {},
            r"link 'link4' is the child of two joints \('joint4', 'extra'\); a URDF is a tree",
        ),
        (  # a loop that never reaches the root
            lambda t: t.replace('<parent link="base"/>', '<parent link="link6"/>'),
            {},
            r"the joints above 'link6' form a loop through link 'link6' and never reach 'base'",
        ),
    ],
    ids=[
        "undeclared-parent",
        "lower-above-upper",
        "lower-equals-upper",
        "nan-limit",
        "limit-not-a-number",
        "negative-effort",
        "nan-joint-origin",
        "two-parents",
        "loop",
    ],
)
def test_urdf_structure_and_limits_are_one_line_errors(tmp_path, edit, kw, match):
    f = _puma_urdf(tmp_path, edit)
    with pytest.raises(URDFError, match=match) as err:
        _arm(f, **kw)
    msg = str(err.value)
    assert msg.startswith(f"URDF file {f}:") and "\n" not in msg


def test_joint_limits_override_checked_and_can_fix_the_file(tmp_path):
    swapped = _puma_urdf(tmp_path, _sub1(r'lower="-10" upper="10"', 'lower="10" upper="-10"'))
    arm = _arm(swapped, joint_limits={"joint1": (-2.0, 2.0)})  # the documented fix
    assert (arm.lower[0], arm.upper[0]) == (-2.0, 2.0)
    f = _puma_urdf(tmp_path, name="ok.urdf")
    for bad, match in (
        ((1.0, -1.0), r"joint_limits\['joint2'\]: the lower limit 1 rad is above"),
        ((0.0, math.nan), r"joint_limits\['joint2'\]: the limits must be numbers"),
        ((0.0,), r"joint_limits\['joint2'\]: need \(lower, upper\) in rad"),
    ):
        with pytest.raises(URDFError, match=match):
            _arm(f, joint_limits={"joint2": bad})


# ---------------------------------------------------------------------- payload placement
def _payload_terms(bare: URDFArm, body: RigidBody, th, thd, gravity):
    """``(M, V, G)`` of ``body`` rigidly fixed to ``bare``'s effector frame, from the bare
    arm's FK and Jacobian only: ``v_c = v + w x (R c)``, ``M = m Jc^T Jc + Jw^T I_w Jw``,
    ``V = m Jc^T a_c + Jw^T (I_w alpha + w x I_w w)`` (``a_c``, ``alpha`` at zero joint
    acceleration: ``d/dt`` of the twist along ``thd``), ``G = -m Jc^T g``."""
    n = bare.n
    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    _, R = bare.fk(q)
    J = bare.jacobian(q)
    Jv, Jw = J[0:3, :], J[3:6, :]
    r = R @ ca.DM(body.com)
    w = Jw @ qd
    vc = Jv @ qd + ca.cross(w, r)
    Jc = ca.jacobian(vc, qd)
    Iw = R @ ca.DM(body.inertia) @ R.T
    ac, alpha = ca.jtimes(vc, q, qd), ca.jtimes(w, q, qd)
    M = body.mass * Jc.T @ Jc + Jw.T @ Iw @ Jw
    V = body.mass * Jc.T @ ac + Jw.T @ (Iw @ alpha + ca.cross(w, Iw @ w))
    G = -body.mass * Jc.T @ ca.DM(gravity)
    f = ca.Function("payload", [q, qd], [M, V, G])
    return (np.array(v, float) for v in f(th, thd))


def test_urdf_payload_terms_equal_an_independent_model_of_the_same_payload():
    """URDFArm(payload=B)'s M, V, G minus the bare arm's equal B's own terms built from
    the bare arm's kinematics (an anisotropic plate, its centre of mass off the effector
    frame, the frame itself offset and turned from tool0, the base turned): the payload
    sits where the effector frame says, with its inertia in that frame's axes."""
    pytest.importorskip("adam.casadi")
    body = RigidBody(
        0.8,
        np.array(rot_rpy(ca.DM([0.4, -0.3, 0.9])))
        @ np.diag([0.004, 0.006, 0.0085])
        @ np.array(rot_rpy(ca.DM([0.4, -0.3, 0.9]))).T,
        com=(0.02, -0.03, 0.05),
    )
    kw = {
        "base_position": (0.1, -0.2, 0.3),
        "base_rpy": (0.1, 0.2, -0.3),
        "effector_xyz": (0.01, 0.02, 0.06),
        "effector_rpy": (0.3, -0.2, 0.5),
    }
    ur5 = data_file("ur5_robot.urdf")
    bare = URDFArm(ur5, "tool0", name="bare", **kw)
    loaded = URDFArm(ur5, "tool0", name="loaded", payload=body, **kw)
    rng = np.random.default_rng(11)
    for _ in range(4):
        th, thd = rng.uniform(-2.5, 2.5, 6), rng.normal(size=6)
        Mb, Vb, Gb = (np.array(v, float) for v in bare.terms(th, thd, G0))
        Ml, Vl, Gl = (np.array(v, float) for v in loaded.terms(th, thd, G0))
        Mp, Vp, Gp = _payload_terms(bare, body, th, thd, G0)
        assert_allclose(Ml - Mb, Mp, rtol=0, atol=1e-12)
        assert_allclose(Vl - Vb, Vp, rtol=0, atol=1e-11)
        assert_allclose(Gl - Gb, Gp, rtol=0, atol=1e-11)
        assert np.abs(Gp).max() > 0.5 and np.abs(Mp).max() > 1e-3  # the payload matters


# ---------------------------------------------------------------------- (8) NaN in a chart
def test_a_chart_that_is_nan_at_the_contact_point_is_named_where_first_evaluated():
    """A user chart z = 0.01 sqrt(-1) + ... (NaN everywhere, finite derivatives): before
    the fix the task was built with a NaN state and the run said only "state has
    non-finite entries"; now the task refuses it naming the chart and the point."""
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    bad = Surface(ca.vertcat(u, v, 0.01 * ca.sqrt(ca.SX(-1.0)) + 0 * u), u, v, "my_dish")
    system = paper_system(effector1=bad, effector1_body=RigidBody.box(1.0, 0.2, 0.2, 0.01))
    with pytest.raises(
        ValueError,
        match=r"Surface 'my_dish': the chart is not defined at \(u, v\) = \(0\.04, -0\.03\): "
        r"its point f\(u, v\) = \[0\.04, -0\.03, nan\] is not finite \(e\.g\. the square root",
    ):
        centering_task(system)
    # A sqrt of a negative number at the point only: the derivative is named.
    dish = Surface(ca.vertcat(u, v, 0.1 * ca.sqrt(u - 0.1)), u, v, "half_dish", flip_normal=True)
    with pytest.raises(ValueError, match=r"Surface 'half_dish': the chart is not defined at"):
        dish.check_regular(0.0, 0.0)
    dish.check_regular(0.3, 0.0)  # defined there


def test_a_chart_whose_curvature_is_not_finite_at_a_regular_point():
    """z = (u - 0.04)^1.5: point and first derivatives finite at u = 0.04 (the chart is
    regular), the second derivative infinite: named there, not later as a NaN state."""
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    s = Surface(ca.vertcat(u, v, (u - 0.04) ** 1.5), u, v, "cusp", flip_normal=True)
    basis = [np.array(b, float) for b in s.basis(0.04, 0.0)]
    assert all(np.all(np.isfinite(b)) for b in basis)
    with pytest.raises(
        ValueError,
        match=r"Surface 'cusp': the chart's second derivatives are not finite at \(u, v\) = "
        r"\(0\.04, 0\): its curvature form H",
    ):
        s.check_regular(0.04, 0.0)
    s.check_regular(0.2, 0.0)


# ---------------------------------------------------------------------- overdamped gains
def _rk4_real_limit() -> float:
    """RK4's stability limit on the negative real axis: the nonzero real root of R(z) = 1
    (R > 0 there), i.e. of ``1 + z/2 + z^2/6 + z^3/24 = 0``."""
    roots = np.roots([1 / 24, 1 / 6, 1 / 2, 1])
    return float(-min(r.real for r in roots if abs(r.imag) < 1e-12))


def _poles(g: Gains) -> tuple[float, float]:
    """Closed form, fast and slow: ``s = -wn (zeta +- sqrt(zeta^2 - 1))``."""
    r = math.sqrt(g.zeta**2 - 1)
    return -g.wn * (g.zeta + r), -g.wn * (g.zeta - r)


@pytest.mark.parametrize("zeta", [1.5, 3.0, 10.0])
def test_rk4_preflight_uses_the_fast_pole_of_overdamped_gains(zeta):
    """The step is refused exactly past RK4's real-axis limit on the fast pole (2.785 /
    |s_fast|; far below the slow pole's and wn's limits), and the reported numbers are
    those of the closed-form poles."""
    g = Gains(zeta, 0.05)
    fast, slow = _poles(g)
    p = Tracker.params(g)
    limit = _rk4_real_limit() / abs(fast)
    assert limit < 0.6 * _rk4_real_limit() / g.wn  # the fast pole decides, not wn
    info = rk4_gain_check(p, 0.99 * limit, quiet=True)
    z = np.array([fast, slow]) * 0.99 * limit
    R = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    assert info["lambda_dt"] == pytest.approx(abs(fast) * 0.99 * limit, rel=1e-9)
    assert info["amplification"] == pytest.approx(np.abs(R).max(), rel=1e-9)
    err = np.abs(R * np.exp(-z) - 1) / np.abs(z)
    assert info["error"] == pytest.approx(err.max(), rel=1e-6)
    assert info["dt_stable"] == pytest.approx(0.99 * limit, rel=2e-3)
    with pytest.raises(ValueError, match=r"RK4 is unstable on the error dynamics") as e:
        rk4_gain_check(p, 1.01 * limit, quiet=True)
    stable = float(re.search(r"Use dt < ([0-9.e+-]+) s", str(e.value)).group(1))
    assert stable == pytest.approx(limit, rel=3e-3)


@pytest.fixture
def preflight_log(caplog):
    """``caplog`` of the preflight's logger (also when ``casroll`` does not propagate)."""
    lg = preflight.log
    lg.addHandler(caplog.handler)
    level = lg.level
    lg.setLevel(logging.WARNING)
    yield caplog
    lg.removeHandler(caplog.handler)
    lg.setLevel(level)


def test_rk4_accuracy_warning_follows_the_fast_pole(preflight_log):
    """zeta = 10: at dt = 0.3 / |s_fast| only the fast mode is integrated inaccurately (its
    error per decay time 3e-4 > 1e-5, the slow one's 1e-10): the warning comes."""
    g = Gains(10.0, 0.05)
    fast, slow = _poles(g)
    dt = 0.3 / abs(fast)
    errs = []
    for s in (fast, slow):
        z = s * dt
        errs.append(abs((1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) * math.exp(-z) - 1) / abs(z))
    assert errs[0] > 1e-5 > 1e-8 > errs[1]
    rk4_gain_check(Tracker.params(g), dt)
    assert any("coarse for the gains" in r.getMessage() for r in preflight_log.records)


@pytest.mark.parametrize("zeta", [1.5, 3.0, 10.0])
def test_zoh_preflight_on_overdamped_gains_against_jury(zeta, preflight_log):
    """The held loop ``Phi = [[1 - T^2 kp/2, T - T^2 kd/2], [-T kp, 1 - T kd]]`` is stable
    iff ``T < 2 / kd = 2 / |s_fast + s_slow|`` (Jury: ``1 + tr + det > 0`` binds for
    zeta >= 1/2): refused just beyond, accepted just below; the accuracy warning comes
    from the fast pole (its held pole against ``exp(s_fast T)``)."""
    g = Gains(zeta, 0.05)
    fast, slow = _poles(g)
    p = Tracker.params(g)
    T_lim = 2 / abs(fast + slow)
    info = zoh_gain_check(p, 0.99 * T_lim, quiet=True)
    assert info["amplification"] < 1
    assert info["lambda_dt"] == pytest.approx(abs(fast) * 0.99 * T_lim, rel=1e-9)
    with pytest.raises(ValueError, match=r"sampled outer loop is unstable") as e:
        zoh_gain_check(p, 1.01 * T_lim, quiet=True)
    rate = float(re.search(r"control rate above ([0-9.e+-]+) Hz", str(e.value)).group(1))
    assert 1 / rate == pytest.approx(T_lim, rel=3e-3)
    # Accuracy: a period where the fast mode is off by > 5 % per decay time, the slow not.
    kp, kd = g.wn**2, 2 * zeta * g.wn
    T = 0.2 / abs(fast)
    Phi = np.array([[1 - T * T * kp / 2, T - T * T * kd / 2], [-T * kp, 1 - T * kd]])
    held = np.sort(np.linalg.eigvals(Phi).real)  # real for these gains: [fast, slow]
    e_fast = abs(held[0] / math.exp(fast * T) - 1) / abs(fast * T)
    e_slow = abs(held[1] / math.exp(slow * T) - 1) / abs(slow * T)
    assert e_fast > 0.05 > 0.01 > e_slow
    preflight_log.clear()
    info = zoh_gain_check(p, T)
    assert info["error"] == pytest.approx(e_fast, rel=1e-6)
    assert any("sampled outer loop differs" in r.getMessage() for r in preflight_log.records)
