"""casroll.base.files (atomic writes, load_npz), casroll.io.folders (run folders) and
casroll.model.identity (model definitions and hashes), at the API level."""

from __future__ import annotations

import os
import pickle
import re

import numpy as np
import pytest

from casroll import Sphere, Surface, paper_system
from casroll.base.files import (
    InputError,
    UnwritableFolderError,
    atomic_write,
    load_npz,
    save_npz,
    writable_dir,
    write_json,
)
from casroll.io.folders import MARKER, SUMMARY, ResultsFolder
from casroll.model.identity import definition_changes, model_definition, model_hash


def test_simulate_still_exports_the_file_helpers():
    import casroll.sim.simulator as sim

    assert sim.atomic_write is atomic_write and sim.save_npz is save_npz


def test_a_failed_atomic_write_leaves_the_old_file_and_no_temp(tmp_path):
    path = write_json(tmp_path / "a.json", {"v": 1})

    def fails(tmp):
        with open(tmp, "w") as fh:
            fh.write("half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        atomic_write(path, fails)
    assert path.read_text().strip().endswith("}") and '"v": 1' in path.read_text()
    assert sorted(os.listdir(tmp_path)) == ["a.json"]


def test_load_npz_names_what_is_wrong(tmp_path):
    good = save_npz(tmp_path / "g.npz", {"a": np.arange(50.0)})
    assert np.array_equal(load_npz(good, ["a"])["a"], np.arange(50.0))
    raw = good.read_bytes()
    cases = {
        "empty": (b"", "is empty"),
        "text": (b"hello\n", "not an .npz (zip) archive"),
        "pickle": (pickle.dumps([1, 2]), "not an .npz (zip) archive"),
        "cut": (raw[:-20], "truncated or damaged"),
        "flip": (raw[:60] + bytes([raw[60] ^ 0xFF]) + raw[61:], "not a readable"),
    }
    for name, (data, message) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(InputError, match=re.escape(message)):
            load_npz(tmp_path / name, what="thing")
    np.savez(tmp_path / "obj.npz", a=np.array([{"x": 1}], dtype=object))
    with pytest.raises(InputError, match="pickled Python objects"):
        load_npz(tmp_path / "obj.npz")
    np.save(tmp_path / "one.npy", np.zeros(3))
    with pytest.raises(InputError, match=r"single \.npy array"):
        load_npz(tmp_path / "one.npy")
    with pytest.raises(InputError, match=r"lacks b \(it holds a\)"):
        load_npz(good, ["a", "b"])
    with pytest.raises(InputError, match="is a folder"):
        load_npz(tmp_path)


def test_writable_dir_names_the_folder_and_the_reason(tmp_path):
    assert writable_dir(tmp_path / "new" / "sub").is_dir()
    (tmp_path / "file").write_text("")
    with pytest.raises(UnwritableFolderError, match=r"cannot write to .*file/x: Not a directory"):
        writable_dir(tmp_path / "file" / "x", hint="Choose another.")


def test_default_run_folders_are_unique_within_one_second(tmp_path):
    folders = [ResultsFolder.new("simulate", base=tmp_path) for _ in range(50)]
    assert len({f.path for f in folders}) == 50
    assert all((f.path / MARKER).is_file() for f in folders)
    f = folders[0]
    f.finish({"ok": True})
    assert sorted(os.listdir(f.path)) == [SUMMARY]


def test_claiming_out_folders(tmp_path):
    # a new nested path: discard removes the folders it made, not the existing parent
    f = ResultsFolder.claim(tmp_path / "a" / "b" / "c", "plan")
    (f.path / "plan.npz").write_bytes(b"x")
    f.discard()
    assert os.listdir(tmp_path) == []
    # an existing empty folder: claimed; discard empties it but keeps it
    (tmp_path / "empty").mkdir()
    f = ResultsFolder.claim(tmp_path / "empty", "plan")
    with pytest.raises(InputError, match="another run is writing to it"):
        ResultsFolder.claim(tmp_path / "empty", "plan")
    f.discard()
    assert os.listdir(tmp_path / "empty") == []
    # a failed computation keeps the results, marked with the reason
    f = ResultsFolder.claim(tmp_path / "kept", "plan")
    f.mark_failed("IPOPT gave up")
    assert "IPOPT gave up" in (f.path / MARKER).read_text()


def test_model_hash_follows_the_physics_only(tmp_path):
    base = paper_system()
    assert model_hash(base) == model_hash(paper_system())
    assert model_hash(base) == model_hash(paper_system(name="renamed"))  # a name is no physics
    variants = {
        "object": paper_system(obj=Sphere(0.15)),
        "object_body.mass": paper_system(object_mass=2.5),
        "gravity": paper_system(gravity=(0.0, 0.0, -9.80)),
    }
    for key, other in variants.items():
        assert model_hash(other) != model_hash(base), key
        changes = definition_changes(model_definition(base), model_definition(other))
        assert any(c.startswith(key) for c in changes), (key, changes)
    # two custom charts of the same name: told apart by their expressions
    import casadi as ca

    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    a = Surface(ca.vertcat(u, v, 0.1 * u**2), u, v, name="bowl")
    b = Surface(ca.vertcat(u, v, 0.2 * u**2), u, v, name="bowl")
    assert repr(a) == repr(b)
    plate = paper_system().arm1.body  # a user chart implies no solid: give its body
    sa = paper_system(effector1=a, effector1_body=plate)
    sb = paper_system(effector1=b, effector1_body=plate)
    assert model_hash(sa) != model_hash(sb)
    assert definition_changes(model_definition(sa), model_definition(sb))[0].startswith(
        "effector1.chart"
    )
