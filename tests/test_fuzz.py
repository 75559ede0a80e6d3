"""The error contract under fire: every subcommand with corrupted files and hostile option values.
(PBDCAE_FUZZ_EXAMPLES=1500 runs the hypothesis part longer than the default 80 examples.)

For each invocation: exit 0, or exit 2 with exactly one stderr line 'pbdcae-gen: error: ...'
(never a traceback, never 'internal error'); the inputs byte-identical afterwards; an output
that did not exist before is still absent after a failure; no temporaries left beside it."""
import builtins
import errno
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import zipfile

import h5py
import numpy as np
import pytest
import torch
from PIL import Image
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbdcae_gen.cli import main
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.robot import JOINT_NAMES
from pbdcae_gen.vision.checkpoint import load_checkpoint, save_checkpoint
from pbdcae_gen.vision.export import model_to_bundle

from bagwriter import write_bag
from conftest import get_model
from test_lab_flow import TOP_XML

BAD_NUMBERS = ["nan", "inf", "-inf", "-1", "0", "1e309", "", "abc", "99999999999999999999", "1.5", "-0"]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    model = get_model("tiny")
    save_checkpoint(model, str(root / "m.pt"))
    from golden import write_bundle
    write_bundle(model_to_bundle(model), str(root / "m.pbb"))
    synthesize(str(root / "demos.h5"), 3, seed=1, height=23, width=21, length=30, progress=False)
    assert main(["train", "dcae", "--data", str(root / "demos.h5"), "-o", str(root / "run"), "--preset", "tiny",
                 "--epochs", "1", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet"]) == 0
    assert main(["train", "lstm", "--encoder", str(root / "run"), "--data", str(root / "demos.h5"),
                 "-o", str(root / "lstm"), "--epochs", "2", "--batch-size", "2", "--device", "cpu", "--quiet"]) == 0
    assert main(["export", str(root / "lstm"), "-o", str(root / "policy"), "--vectors", "1"]) == 0
    return root


def snapshot(root):
    """Digest of every file below root (names and bytes)."""
    out = {}
    for dp, _, files in os.walk(root):
        for f in files:
            p = os.path.join(dp, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, root)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def check_contract(argv, capsys, inputs_root, output=None):
    before = snapshot(inputs_root)
    existed = output is not None and os.path.exists(output)
    capsys.readouterr()
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:               # argparse
        rc = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
    if rc != 0:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2 and len(lines) == 1 and lines[0].startswith("pbdcae-gen: error: "), (argv, rc, err)
        if output is not None and not existed:
            assert not os.path.exists(output), (argv, "a failed command left its output")
    if output is not None:
        parent = os.path.dirname(os.path.abspath(output))
        if os.path.isdir(parent):
            left = [n for n in os.listdir(parent) if n.startswith(".") and ".tmp-" in n]
            assert not left, (argv, left)
    after = snapshot(inputs_root)
    changed = {k for k in before if before[k] != after.get(k)}
    assert not changed, (argv, "inputs changed", changed)
    return rc, err


# ------------------------------------------------------------------ hostile option values
OPTION_CASES = [
    ("export", "{root}/m.pt", "-o", "{out}", "--clock-mhz", "{v}"),
    ("export", "{root}/m.pt", "-o", "{out}", "--target-fps", "{v}"),
    ("export", "{root}/m.pt", "-o", "{out}", "--vectors", "{v}"),
    ("export", "{root}/m.pt", "-o", "{out}", "--seed", "{v}"),
    ("export", "{root}/m.pt", "-o", "{out}", "--fifo-depth", "pool1_out={v}"),
    ("export", "{root}/m.pt", "-o", "{out}", "--fold", "conv2={v}x5"),
    ("report", "{root}/m.pbb", "--clock-mhz", "{v}"),
    ("init", "--preset", "tiny", "-o", "{out}", "--negative-gamma", "{v}"),
    ("init", "--preset", "tiny", "-o", "{out}", "--seed", "{v}"),
    ("data", "synth", "-o", "{out}", "--episodes", "{v}", "--size", "23x21", "--length", "20", "--quiet"),
    ("data", "synth", "-o", "{out}", "--episodes", "1", "--size", "{v}", "--quiet"),
    ("data", "show", "{root}/demos.h5", "-o", "{out}", "--frames", "{v}"),
    ("data", "show", "{root}/demos.h5", "-o", "{out}", "--episode", "{v}"),
    ("train", "dcae", "--data", "{root}/demos.h5", "-o", "{out}", "--preset", "tiny", "--epochs", "1", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet", "--epochs", "{v}"),
    ("train", "dcae", "--data", "{root}/demos.h5", "-o", "{out}", "--preset", "tiny", "--epochs", "1", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet", "--lr", "{v}"),
    ("train", "dcae", "--data", "{root}/demos.h5", "-o", "{out}", "--preset", "tiny", "--epochs", "1", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet", "--workers", "{v}"),
    ("train", "lstm", "--encoder", "{root}/run", "--data", "{root}/demos.h5", "-o", "{out}", "--epochs", "1", "--batch-size", "2", "--device", "cpu", "--quiet", "--clip", "{v}"),
    ("train", "lstm", "--encoder", "{root}/run", "--data", "{root}/demos.h5", "-o", "{out}", "--epochs", "1", "--batch-size", "2", "--device", "cpu", "--quiet", "--alpha", "{v}"),
    ("train", "lstm", "--encoder", "{root}/run", "--data", "{root}/demos.h5", "-o", "{out}", "--epochs", "1", "--batch-size", "2", "--device", "cpu", "--quiet",
     "--val-every", "{v}"),
    ("eval", "dcae", "{root}/run", "--data", "{root}/demos.h5", "-o", "{out}", "--max-frames", "{v}"),
    ("eval", "lstm", "{root}/lstm", "--data", "{root}/demos.h5", "-o", "{out}", "--episode", "{v}", "--quiet"),
    ("hls-report", "{root}/policy", "--report", "{v}"),
    ("run", "--policy", "{root}/lstm", "--data", "{root}/demos.h5", "--max-joint-step", "{v}"),
    ("run", "--policy", "{root}/policy", "--data", "{root}/demos.h5", "--episode", "{v}"),
    ("rollout", "--policy", "{root}/lstm", "--episodes", "{v}", "--steps", "3", "-o", "{out}", "--quiet"),
    ("rollout", "--policy", "{root}/lstm", "--episodes", "1", "--steps", "{v}", "--quiet"),
    ("train", "dagger", "--policy", "{root}/lstm", "--data", "{root}/demos.h5", "-o", "{out}", "--episodes", "1",
     "--steps", "3", "--epochs", "1", "--quiet", "--expert-mix", "{v}"),
    ("train", "dagger", "--policy", "{root}/lstm", "--data", "{root}/demos.h5", "-o", "{out}", "--episodes", "1",
     "--steps", "3", "--epochs", "1", "--quiet", "--gripper-weight", "{v}"),
    ("train", "dagger", "--policy", "{root}/lstm", "--data", "{root}/demos.h5", "-o", "{out}", "--episodes", "1",
     "--steps", "3", "--epochs", "1", "--quiet", "--rounds", "{v}"),
    ("train", "dcae", "--data", "{root}/demos.h5", "-o", "{out}", "--preset", "tiny", "--epochs", "1", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet", "--foreground-weight", "{v}"),
    ("eval", "readback", "{root}/run", "--data", "{root}/demos.h5", "--frame", "{v}"),
    ("recipe", "show", "paper", "--variants", "{v}"),
    ("dataflow", "{root}/policy", "--frames", "{v}"),
    ("dataflow", "{root}/policy", "--fifo-depth", "{v}"),
    ("csim", "{root}/policy", "--frames", "{v}"),
    ("bench", "cpu", "{root}/m.pbb", "--threads", "{v}", "--no-torch"),
    ("train", "readout", "--policy", "{root}/policy", "--data", "{root}/demos.h5", "-o", "{out}", "--quiet",
     "--plan-ridge", "{v}"),
    ("train", "readout", "--policy", "{root}/policy", "--data", "{root}/demos.h5", "-o", "{out}", "--quiet",
     "--feature-hold", "{v}"),
]


@pytest.mark.parametrize("case", OPTION_CASES, ids=lambda c: "-".join(x for x in c[:2] if "{" not in x))
@pytest.mark.parametrize("value", BAD_NUMBERS)
def test_hostile_option_values(world, tmp_path_factory, capsys, case, value):
    out = tmp_path_factory.mktemp("out") / "result"
    argv = [a.format(root=world, out=out, v=value) for a in case]
    check_contract(argv, capsys, world, out)


# ------------------------------------------------------------------ corrupted files
def corrupt(kind: str, src, dst):
    data = open(src, "rb").read()
    if kind == "zero":
        return b""
    if kind == "truncated":
        return data[: max(1, len(data) // 3)]
    if kind == "random":
        return os.urandom(max(64, min(len(data), 4096)))
    if kind == "text":
        return b"this is not what you think it is\n"
    if kind == "json-list":
        return b"[1, 2, 3]"
    if kind == "zip-other":
        import io
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr("manifest.json", json.dumps({"format": "pbdcae-encoder-bundle", "version": 1,
                                                      "input": {"height": 23, "width": 21, "channels": 3,
                                                                "dtype": "uint8"}, "layers": "conv1"}))
        return buf.getvalue()
    raise ValueError(kind)


FILE_CASES = [
    # (file to corrupt, relative to world; command using it, with {f} for the corrupted copy)
    ("m.pt", ("export", "{f}", "-o", "{out}")),
    ("m.pt", ("report", "{f}")),
    ("m.pt", ("bench", "cpu", "{f}", "--no-torch")),
    ("m.pbb", ("export", "{f}", "-o", "{out}")),
    ("m.pbb", ("report", "{f}")),
    ("demos.h5", ("data", "show", "{f}", "-o", "{out}")),
    ("demos.h5", ("train", "dcae", "--data", "{f}", "-o", "{out}", "--preset", "tiny", "--epochs", "1",
                  "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet")),
    ("demos.h5", ("eval", "dcae", "{root}/run", "--data", "{f}", "-o", "{out}")),
    ("lstm/lstm.pt", ("export", "{fdir}", "-o", "{out}")),
    ("lstm/lstm.pt", ("run", "--policy", "{fdir}", "--data", "{root}/demos.h5")),
    ("policy/project.json", ("csim", "{fdir}")),
    ("policy/project.json", ("dataflow", "{fdir}")),
    ("policy/project.json", ("run", "--policy", "{fdir}", "--data", "{root}/demos.h5")),
    ("policy/host/lstm.npz", ("run", "--policy", "{fdir}", "--data", "{root}/demos.h5")),
    ("policy/bundle.pbb", ("run", "--policy", "{fdir}", "--data", "{root}/demos.h5", "--backend", "cpu")),
    ("policy/host/lstm.npz", ("train", "readout", "--policy", "{fdir}", "--data", "{root}/demos.h5", "-o", "{out}",
                              "--quiet")),
    ("policy/bundle.pbb", ("train", "readout", "--policy", "{fdir}", "--data", "{root}/demos.h5", "-o", "{out}",
                           "--quiet")),
    ("demos.h5", ("train", "readout", "--policy", "{root}/policy", "--data", "{f}", "-o", "{out}", "--quiet")),
    ("run/run.json", ("train", "dcae", "--data", "{root}/demos.h5", "-o", "{fdir}", "--preset", "tiny",
                      "--epochs", "2", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet",
                      "--resume")),
]
KINDS = ["zero", "truncated", "random", "text", "json-list", "zip-other"]


@pytest.mark.parametrize("case", FILE_CASES, ids=lambda c: c[0].replace("/", "-") + "-" + c[1][0])
@pytest.mark.parametrize("kind", KINDS)
def test_corrupted_files(world, tmp_path_factory, capsys, case, kind):
    rel, cmd = case
    scratch = tmp_path_factory.mktemp("bad")
    top = rel.split("/")[0]
    src = world / top
    if src.is_dir():
        shutil.copytree(src, scratch / top, ignore=shutil.ignore_patterns("csim_build"))
    else:
        shutil.copy(src, scratch / top)
    target = scratch / rel
    target.write_bytes(corrupt(kind, world / rel, target))
    out = scratch / "result"
    argv = [a.format(root=world, out=out, f=scratch / top, fdir=scratch / top) for a in cmd]
    if cmd[-1] == "--resume":               # the corrupted run folder is the output itself
        check_contract(argv, capsys, world)
    else:
        check_contract(argv, capsys, world, out)


# ------------------------------------------------------------------ malformed fields (hypothesis)
JSON_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-2 ** 70, 2 ** 70), st.floats(allow_nan=True),
                        st.text(max_size=8), st.lists(st.integers(-3, 3), max_size=3),
                        st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


def _paths(obj, prefix=()):
    """Every key path of a JSON document."""
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _set(obj, path, value):
    if not path:
        return value
    obj[path[0]] = _set(obj[path[0]], path[1:], value)
    return obj


@settings(max_examples=int(os.environ.get("PBDCAE_FUZZ_EXAMPLES", "80")), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), target=st.sampled_from(["bundle", "project", "run"]))
def test_malformed_fields(world, tmp_path_factory, capsys, data, target):
    scratch = tmp_path_factory.mktemp("field")
    if target == "bundle":
        with zipfile.ZipFile(world / "m.pbb") as zf:
            members = {n: zf.read(n) for n in zf.namelist()}
        doc = json.loads(members["manifest.json"])
    else:
        src = world / ("policy" if target == "project" else "run")
        shutil.copytree(src, scratch / src.name, ignore=shutil.ignore_patterns("csim_build"))
        name = "project.json" if target == "project" else "run.json"
        doc = json.loads((scratch / src.name / name).read_text())
    path = data.draw(st.sampled_from(list(_paths(doc))[1:]))
    doc = _set(doc, path, data.draw(JSON_VALUES))
    text = json.dumps(doc)
    if target == "bundle":
        members["manifest.json"] = text.encode()
        with zipfile.ZipFile(scratch / "m.pbb", "w") as zf:
            for n, b in members.items():
                zf.writestr(n, b)
        argv = ["export", scratch / "m.pbb", "-o", scratch / "out", "--vectors", "1"]
    elif target == "project":
        (scratch / "policy" / "project.json").write_text(text)
        argv = ["dataflow", scratch / "policy"]
    else:
        (scratch / "run" / "run.json").write_text(text)
        argv = ["train", "dcae", "--data", world / "demos.h5", "-o", scratch / "run", "--preset", "tiny",
                "--epochs", "2", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet", "--resume"]
    check_contract(argv, capsys, world, scratch / "out" if target == "bundle" else None)


# ------------------------------------------------------------------ outputs that are inputs
@pytest.mark.parametrize("argv", [
    ("data", "show", "{root}/demos.h5", "-o", "{root}/demos.h5", "--force"),
    ("export", "{root}/run", "-o", "{root}/run", "--force"),
    ("export", "{root}/run", "-o", "{root}", "--force"),
    ("export", "{root}/m.pt", "-o", "{root}/m.pt", "--force"),
    ("train", "dcae", "--data", "{root}/demos.h5", "-o", "{root}/demos.h5", "--preset", "tiny", "--force",
     "--epochs", "1", "--quiet"),
    ("train", "lstm", "--encoder", "{root}/run", "--data", "{root}/demos.h5", "-o", "{root}/run", "--force",
     "--epochs", "1", "--quiet"),
    ("eval", "dcae", "{root}/run", "--data", "{root}/demos.h5", "-o", "{root}/run", "--force"),
    ("rollout", "--policy", "{root}/lstm", "--episodes", "1", "--steps", "3", "-o", "{root}/lstm", "--force"),
    ("data", "import", "frames", "{root}", "-o", "{root}/x.h5"),
    ("train", "dagger", "--policy", "{root}/lstm", "--data", "{root}/demos.h5", "-o", "{root}/lstm", "--force",
     "--episodes", "1", "--steps", "3", "--epochs", "1", "--quiet"),
    ("train", "dagger", "--policy", "{root}/lstm", "--data", "{root}/demos.h5", "-o", "{root}", "--force",
     "--episodes", "1", "--steps", "3", "--epochs", "1", "--quiet"),
    ("eval", "readback", "{root}/run", "--data", "{root}/demos.h5", "-o", "{root}/run", "--force"),
])
def test_an_output_never_destroys_an_input(world, capsys, argv):
    rc, err = check_contract([a.format(root=world) for a in argv], capsys, world)
    assert rc == 2 and ("is the input" in err or "contains the input" in err or "lies inside the input" in err), err


def test_recipe_and_dagger_never_take_over_a_foreign_folder(world, capsys):
    """--force replaces a recipe's or DAgger's own folder only, never another non-empty one."""
    for argv in (["recipe", "run", "paper", "-o", world, "--force", "--scale", "ci"],
                 ["train", "dagger", "--policy", world / "lstm", "--data", world / "demos.h5", "-o",
                  world / "run", "--force", "--episodes", "1", "--steps", "3", "--epochs", "1", "--quiet"]):
        rc, err = check_contract(argv, capsys, world)
        assert rc == 2 and "is not a" in err, err


def test_existing_outputs_need_force(world, tmp_path, capsys):
    (tmp_path / "sheet.png").write_bytes(b"mine")
    rc, err = check_contract(["data", "show", world / "demos.h5", "-o", tmp_path / "sheet.png"], capsys, world)
    assert rc == 2 and "--force" in err and (tmp_path / "sheet.png").read_bytes() == b"mine"
    (tmp_path / "roll").mkdir()
    (tmp_path / "roll" / "rollouts.json").write_text("{}")
    rc, err = check_contract(["rollout", "--policy", world / "lstm", "--episodes", "1", "--steps", "3",
                              "-o", tmp_path / "roll", "--quiet"], capsys, world)
    assert rc == 2 and "--force" in err and (tmp_path / "roll" / "rollouts.json").read_text() == "{}"


# ------------------------------------------------------------------ a failing disk, racing writers
@pytest.mark.parametrize("where", ["os.replace", "tempfile.mkdtemp", "builtins.open"])
def test_environment_errors_are_one_line_and_leave_nothing(world, tmp_path, capsys, monkeypatch, where):
    import builtins
    import tempfile
    real = {"os.replace": os.replace, "tempfile.mkdtemp": tempfile.mkdtemp, "builtins.open": builtins.open}[where]
    out = tmp_path / "hls"

    def failing(*a, **k):
        target = str(a[0]) if a else ""
        if where == "builtins.open" and str(tmp_path) not in target:     # only the export's own writes
            return real(*a, **k)
        raise OSError(errno.ENOSPC, "No space left on device", target or None)
    mod, name = where.split(".")
    monkeypatch.setattr({"os": os, "tempfile": tempfile, "builtins": builtins}[mod], name, failing)
    rc, err = check_contract(["export", world / "m.pt", "-o", out, "--vectors", "1"], capsys, world, out)
    monkeypatch.undo()
    assert rc == 2 and "No space left on device" in err


def test_two_exports_race_for_one_output(world, tmp_path):
    out = tmp_path / "hls"
    codes = []

    def export():
        codes.append(main(["export", str(world / "m.pbb"), "-o", str(out), "--vectors", "1"]))
    threads = [threading.Thread(target=export) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(codes) == [0, 2]
    assert json.loads((out / "project.json").read_text())["format"] == "pbdcae-hls-project"
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".")]


def test_same_inputs_give_byte_identical_bundles_and_projects(world, tmp_path):
    for k in ("a", "b"):
        assert main(["export", str(world / "m.pbb"), "-o", str(tmp_path / k), "--vectors", "1"]) == 0
    a, b = snapshot(tmp_path / "a"), snapshot(tmp_path / "b")
    assert a == b
    assert oct(os.stat(tmp_path / "a").st_mode & 0o777) == oct(0o777 & ~_umask())


def _umask():
    u = os.umask(0)
    os.umask(u)
    return u


def test_loss_weights_all_zero_and_stale_checkpoint_temporaries(world, tmp_path, capsys):
    rc, err = check_contract(["train", "lstm", "--encoder", world / "run", "--data", world / "demos.h5",
                              "-o", tmp_path / "l", "--alpha", "0", "--beta", "0", "--gamma", "0", "--quiet"],
                             capsys, world, tmp_path / "l")
    assert rc == 2 and "must not all be 0" in err and "--alpha" in err
    run = tmp_path / "run"
    shutil.copytree(world / "run", run)
    (run / ".ckpt-killed.pt").write_bytes(b"partial")
    assert main(["train", "dcae", "--data", str(world / "demos.h5"), "-o", str(run), "--preset", "tiny",
                 "--epochs", "2", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet",
                 "--resume"]) == 0
    assert not (run / ".ckpt-killed.pt").exists()


def test_a_full_disk_during_data_synth(tmp_path, capsys, monkeypatch):
    """A real 2 MiB file system (tmpfs, where the machine lets us mount one: root, as CI runs);
    elsewhere the same folder with the free space the writer sees cut to 2 MiB.  One error
    line, no .part left."""
    import subprocess
    disk = tmp_path / "disk"
    disk.mkdir()
    try:
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)],
                                 capture_output=True).returncode == 0
    except OSError:                          # no mount command at all
        mounted = False
    if not mounted:
        real = shutil.disk_usage
        def two_mib(p):                      # 2 MiB less what the folder already holds
            if not str(p).startswith(str(disk)):
                return real(p)
            used = sum(f.stat().st_size for f in disk.iterdir())
            return real(p)._replace(free=max(0, (2 << 20) - used))
        monkeypatch.setattr(shutil, "disk_usage", two_mib)
    try:
        rc, err = check_contract(["data", "synth", "-o", disk / "d.h5", "--episodes", "20", "--size", "64x64",
                                  "--length", "40", "--quiet"], capsys, tmp_path / "none", disk / "d.h5")
        assert rc == 2 and "No space left on device" in err
        assert os.listdir(disk) == []
    finally:
        if mounted:
            subprocess.run(["umount", str(disk)], capture_output=True)


# ------------------------------------------------------------------ issue 25: the remainder
@pytest.fixture
def small_disk(tmp_path, monkeypatch):
    """small_disk(bytes) -> a folder on a file system of that size: a real tmpfs where the machine
    lets us mount one (root, as CI runs); elsewhere Python-level writes below it fail with ENOSPC
    past that many bytes (which covers the writers that write through Python)."""
    mounts = []

    def make(size: int):
        disk = tmp_path / f"disk{len(mounts)}"
        disk.mkdir()
        try:
            ok = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(disk)],
                                capture_output=True).returncode == 0
        except OSError:
            ok = False
        if ok:
            mounts.append(disk)
            return disk
        real_open, used = builtins.open, [0]

        class Limited:
            def __init__(self, f):
                self._f = f

            def write(self, b):
                used[0] += len(b)
                if used[0] > size:
                    raise OSError(errno.ENOSPC, "No space left on device")
                return self._f.write(b)

            def __getattr__(self, name):
                return getattr(self._f, name)

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self._f.close()

        def limited_open(file, mode="r", *a, **k):
            f = real_open(file, mode, *a, **k)
            return Limited(f) if str(file).startswith(str(disk)) and any(c in mode for c in "wax") else f
        monkeypatch.setattr(builtins, "open", limited_open)
        return disk
    yield make
    for disk in mounts:
        subprocess.run(["umount", str(disk)], capture_output=True)


def test_a_full_disk_in_init_names_the_checkpoint_and_leaves_nothing(small_disk, tmp_path, capsys):
    disk = small_disk(64 << 10)                # the paper preset's checkpoint is far larger
    rc, err = check_contract(["init", "--preset", "paper", "-o", disk / "m.pt"], capsys, tmp_path / "none",
                             disk / "m.pt")
    assert rc == 2 and "m.pt" in err and "No space left on device" in err and ".ckpt-" not in err, err
    assert os.listdir(disk) == []


def test_a_full_disk_in_train_dcae_at_the_first_and_a_later_checkpoint(world, small_disk, capsys):
    argv = ["train", "dcae", "--data", world / "demos.h5", "--preset", "tiny", "--epochs", "3",
            "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet"]
    ckpt = os.path.getsize(world / "run" / "model.pt")
    first = small_disk(ckpt // 2)              # the first checkpoint does not fit: no run folder left
    rc, err = check_contract(argv + ["-o", first / "run"], capsys, world, first / "run")
    assert rc == 2 and "model.pt" in err and "No space left on device" in err, err
    assert os.listdir(first) == []
    later = small_disk(ckpt * 3 // 2 + (16 << 10))   # one fits, the next beside it does not
    rc, err = check_contract(argv + ["-o", later / "run"], capsys, world)
    assert rc == 2 and "model.pt" in err and "No space left on device" in err, err
    assert not [n for n in os.listdir(later / "run") if n.startswith(".")]     # no partial temporary
    assert load_checkpoint(str(later / "run"))[1]["epoch"] >= 1       # the last complete one stays


@pytest.mark.parametrize("argv", [
    ("init", "--preset", "tiny", "-o", "{loop}"),
    ("init", "--preset", "tiny", "-o", "{loop}", "--force"),
    ("export", "{loop}", "-o", "{out}"),
    ("export", "{root}/m.pbb", "-o", "{loop}", "--force"),
    ("data", "show", "{root}/demos.h5", "-o", "{loop}", "--force"),
])
def test_symlink_loops_are_refused_in_one_line(world, tmp_path, capsys, argv):
    os.symlink(tmp_path / "B", tmp_path / "A")
    os.symlink(tmp_path / "A", tmp_path / "B")
    rc, err = check_contract([a.format(root=world, loop=tmp_path / "A", out=tmp_path / "out") for a in argv],
                             capsys, world, tmp_path / "out")
    assert rc == 2 and "symbolic link loop" in err, err
    assert os.readlink(tmp_path / "A") == str(tmp_path / "B")     # the link itself is not replaced


def _set_train_state(path, edit):
    payload = torch.load(path, map_location="cpu", weights_only=True)
    edit(payload["train_state"]) if callable(edit) else payload.__setitem__("train_state", edit)
    torch.save(payload, path)


RESUME_CASES = [   # (run, what to do to its train_state, a word the error must contain)
    ("run", lambda ts: ts["optimizer"].__setitem__("param_groups", []), "train_state.optimizer"),
    ("run", lambda ts: ts.__setitem__("optimizer", "x"), "train_state.optimizer"),
    ("run", lambda ts: ts["optimizer"]["param_groups"][0].__setitem__("params", [0, 1]), "train_state.optimizer"),
    ("run", lambda ts: ts.__setitem__("epoch", -5), "train_state.epoch"),
    ("run", lambda ts: ts.__setitem__("epoch", "1"), "train_state.epoch"),
    ("run", lambda ts: ts.__setitem__("wall_s", float("nan")), "train_state.wall_s"),
    ("run", lambda ts: ts.__setitem__("step_in_epoch", 10 ** 9), "train_state.step_in_epoch"),
    ("run", lambda ts: ts.pop("global_step"), "train_state.global_step"),
    ("run", "x", "train_state"),
    ("run", lambda ts: ts.__setitem__("epoch", 3), "--epochs 2: the run in"),     # --epochs 2 < the 3 trained
    ("lstm", lambda ts: ts.__setitem__("optimizer", "x"), "train_state.optimizer"),
    ("lstm", lambda ts: ts.__setitem__("epoch", -5), "train_state.epoch"),
    ("lstm", lambda ts: ts.__setitem__("epoch", 3), "nothing to do"),
]


@pytest.mark.parametrize("case", RESUME_CASES, ids=lambda c: f"{c[0]}-{c[2].split('.')[-1]}")
def test_malformed_resume_states_are_one_line_naming_the_field(world, tmp_path, capsys, case):
    run, edit, word = case
    shutil.copytree(world / run, tmp_path / run)
    _set_train_state(tmp_path / run / ("model.pt" if run == "run" else "lstm.pt"), edit)
    if run == "run":
        argv = ["train", "dcae", "--data", world / "demos.h5", "-o", tmp_path / run, "--preset", "tiny",
                "--epochs", "2", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet", "--resume"]
    else:
        argv = ["train", "lstm", "--encoder", world / "run", "--data", world / "demos.h5", "-o", tmp_path / run,
                "--epochs", "2", "--batch-size", "2", "--device", "cpu", "--quiet", "--resume"]
    before = snapshot(tmp_path / run)
    rc, err = check_contract(argv, capsys, world)
    assert rc == 2 and word in err, err
    assert snapshot(tmp_path / run) == before          # the run is left as it was


@pytest.mark.parametrize("rate", ["1e12", "1e9", "10001"])
def test_data_import_rosbag_refuses_a_rate_out_of_range(tmp_path, capsys, rate):
    rng = np.random.default_rng(0)
    names = ["head_pan", *[f"j{k}" for k in range(12)], "torso"]
    images = [(10.0 + t, rng.integers(0, 256, size=(24, 32, 3), dtype=np.uint8)) for t in np.arange(0, 0.5, 1 / 30)]
    joints = [(10.0 + t, np.full(14, 0.1 + t)) for t in np.arange(-0.1, 0.6, 0.01)]
    bag = tmp_path / "in" / "b.bag"
    bag.parent.mkdir()
    write_bag(bag, 1, images, joints, [(9.9, 0.0)], names)
    out = tmp_path / "o.h5"
    rc, err = check_contract(["data", "import", "rosbag", bag, "-o", out, "--image-topic", "/head_camera/image_raw",
                              "--joint-topic", "/joint_states", "--joint-names", ",".join(f"j{k}" for k in range(12)),
                              "--rate", rate], capsys, tmp_path / "in", out)
    assert rc == 2 and "--rate" in err and "<= 10000" in err, err


def _foreign_attrs(src, dst):
    """demos.h5 as another tool writes it: fixed-length byte strings, numpy 32-bit and float scalars."""
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        a = f.attrs
        a["format"] = np.bytes_(a["format"].encode())
        a["version"], a["height"], a["width"] = np.int32(1), np.float64(a["height"]), np.int16(a["width"])
        a["joint_names"] = np.array([n.encode() for n in a["joint_names"]], dtype="S24")
        for g in f["episodes"].values():
            g.attrs["split"] = np.bytes_(g.attrs["split"].encode())
            g.attrs["rate_hz"] = np.float32(g.attrs["rate_hz"])
            g.attrs["source"] = np.bytes_(b"another tool")


def test_data_show_reads_foreign_attribute_types_and_names_bad_ones(world, tmp_path, capsys):
    _foreign_attrs(world / "demos.h5", tmp_path / "foreign.h5")
    rc, err = check_contract(["data", "show", tmp_path / "foreign.h5", "-o", tmp_path / "a.png"], capsys, world,
                             tmp_path / "a.png")
    assert rc == 0 and (tmp_path / "a.png").is_file(), err
    for level, key, value, word in [("file", "joint_names", np.int64(3), "'joint_names'"),
                                    ("file", "height", np.array([1, 2]), "'height'"),
                                    ("file", "version", np.bool_(True), "'version'"),
                                    ("episode", "rate_hz", np.array([1.0, 2.0]), "'rate_hz'"),
                                    ("episode", "rate_hz", np.float64("nan"), "'rate_hz'")]:
        bad = tmp_path / f"bad-{key}.h5"
        shutil.copy(tmp_path / "foreign.h5", bad)
        with h5py.File(bad, "r+") as f:
            (f.attrs if level == "file" else next(iter(f["episodes"].values())).attrs)[key] = value
        rc, err = check_contract(["data", "show", bad, "-o", tmp_path / "b.png"], capsys, world, tmp_path / "b.png")
        assert rc == 2 and word in err, (key, err)


def test_eval_lstm_without_validation_episodes_is_one_line(world, tmp_path, capsys):
    shutil.copy(world / "demos.h5", tmp_path / "no_val.h5")
    with h5py.File(tmp_path / "no_val.h5", "r+") as f:
        for g in f["episodes"].values():
            g.attrs["split"] = "train"
    rc, err = check_contract(["eval", "lstm", world / "lstm", "--data", tmp_path / "no_val.h5", "-o",
                              tmp_path / "ev", "--quiet"], capsys, world, tmp_path / "ev")
    assert rc == 2 and "no val episodes" in err, err


@pytest.mark.parametrize("field,value", [("TargetClockPeriod", "0"), ("TargetClockPeriod", "-5"),
                                         ("TargetClockPeriod", "nan"), ("Interval-max", "9" * 400),
                                         ("Worst-caseLatency", "-1"), ("LUT", "1" + "0" * 30)])
def test_hls_report_refuses_impossible_csynth_fields(world, tmp_path, capsys, field, value):
    text = re.sub(f"<{field}>[^<]*</{field}>", f"<{field}>{value}</{field}>", TOP_XML.format(top="pbdcae_encoder"), 1)
    assert value in text
    (tmp_path / "r.xml").write_text(text)
    rc, err = check_contract(["hls-report", world / "policy", "--report", tmp_path / "r.xml"], capsys, world)
    assert rc == 2 and field in err and "r.xml" in err, err


PROJECT_CASES = [   # (project.json edit, command, what the one line must name)
    (lambda m: m.__setitem__("clock_mhz", float("nan")), "dataflow", "clock_mhz"),
    (lambda m: m.__setitem__("clock_mhz", -200), "dataflow", "clock_mhz"),
    (lambda m: m.__setitem__("clock_mhz", "200"), "dataflow", "clock_mhz"),
    (lambda m: m.__setitem__("clock_mhz", float("nan")), "plan", "clock_mhz"),
    (lambda m: m.__setitem__("clock_mhz", -200), "plan", "clock_mhz"),
    (lambda m: m.pop("fifo_depths"), "dataflow", "fifo_depths"),
    (lambda m: m["fifo_depths"].__setitem__(next(iter(m["fifo_depths"])), "4"), "dataflow", "fifo_depths"),
    (lambda m: m["folding"].__setitem__("conv1", {"pe": 1.5, "simd": 1}), "dataflow", "folding.conv1"),
    (lambda m: m.__setitem__("board", ""), "dataflow", "board"),
    (lambda m: m.__setitem__("features", m["features"] + 1), "csim", "features"),
    (lambda m: m.__setitem__("features", m["features"] + 1), "run", "features"),
    (lambda m: m.__setitem__("features", m["features"] + 1), "dataflow", "features"),
    ("{oops", "plan", "not readable JSON"),
]


@pytest.mark.parametrize("case", PROJECT_CASES, ids=lambda c: f"{c[1]}-{c[2].split()[0]}")
def test_project_fields_are_checked_in_one_place(world, tmp_path, capsys, case):
    edit, cmd, word = case
    proj = tmp_path / "policy"
    shutil.copytree(world / "policy", proj, ignore=shutil.ignore_patterns("csim_build"))
    if callable(edit):
        man = json.loads((proj / "project.json").read_text())
        edit(man)
        (proj / "project.json").write_text(json.dumps(man))
    else:
        (proj / "project.json").write_text(edit)
    argv = {"dataflow": ["dataflow", proj], "plan": ["plan", proj], "csim": ["csim", proj, "--frames", "1"],
            "run": ["run", "--policy", proj, "--data", world / "demos.h5", "--backend", "csim"]}[cmd]
    rc, err = check_contract(argv, capsys, world)
    assert rc == 2 and word in err and "project.json" in err, err


@pytest.mark.parametrize("argv,word", [
    (("plan", "{root}/m.pbb", "--board", ""), "--board ''"),
    (("plan", "{root}/m.pbb", "--fold", "conv2=1x1", "--fold", "conv2=7x5"), "folded twice"),
    (("export", "{root}/m.pbb", "-o", "{out}", "--fold", "conv1=1x1", "--fold", "conv1=1x1"), "folded twice"),
])
def test_plan_options_that_were_silently_accepted(world, tmp_path, capsys, argv, word):
    rc, err = check_contract([a.format(root=world, out=tmp_path / "out") for a in argv], capsys, world,
                             tmp_path / "out")
    assert rc == 2 and word in err, err


@pytest.mark.parametrize("argv", [
    ("data", "synth", "-o", "{out}", "--episodes", "1", "--size", "23x21", "--length", "20", "--quiet", "--force"),
    ("data", "import", "frames", "{root}/frames", "-o", "{out}", "--force"),
])
def test_a_folder_as_the_demonstration_output_is_named_and_nothing_left(world, tmp_path, capsys, argv):
    ep = tmp_path / "frames" / "ep0"
    ep.mkdir(parents=True)
    for k in range(3):
        Image.fromarray(np.full((23, 21, 3), 40 * k, np.uint8)).save(ep / f"img_{k:03d}.png")
    (ep / "joints.csv").write_text(",".join(["frame", *JOINT_NAMES, "gripper"])
                                   + "\n" + "".join(f"img_{k:03d}.png," + ",".join(["0"] * 12) + ",0\n"
                                                    for k in range(3)))
    out = tmp_path / "existing"
    out.mkdir()
    rc, err = check_contract([a.format(root=tmp_path, out=out) for a in argv], capsys, world)
    assert rc == 2 and f"{out}: is a folder" in err and ".part" not in err, err
    assert not [n for n in os.listdir(tmp_path) if n.endswith(".part")]


# ------------------------------------------------------------------ issue 25: temporaries, full and read-only disks
@pytest.fixture
def tmpfs(tmp_path):
    """tmpfs(size, ro=False) -> a folder on a real tmpfs of that many bytes (read-only if asked).
    Needs root (CI runs as root); as root a failed mount fails the test, so the skip below can only
    happen on a machine where mounting is not allowed at all (it is skipped there, not simulated)."""
    mounts = []

    def make(size: int, ro: bool = False):
        disk = tmp_path / f"tmpfs{len(mounts)}"
        disk.mkdir()
        opts = f"size={size}" + (",ro" if ro else "")
        try:
            r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(disk)], capture_output=True,
                               text=True)
            ok, why = r.returncode == 0, r.stderr.strip()
        except OSError as exc:
            ok, why = False, str(exc)
        if not ok and os.geteuid() == 0:
            pytest.fail(f"mount -t tmpfs failed as root: {why}")
        if not ok:
            pytest.skip("cannot mount a tmpfs here (not root): the full-disk cases need a real one")
        mounts.append(disk)
        return disk
    yield make
    for disk in mounts:
        subprocess.run(["umount", str(disk)], capture_output=True)


_SLEEPING_WRITER = """
import sys, time
from pbdcae_gen.data.demofile import DemoWriter
w = DemoWriter(sys.argv[1], 23, 21)
print(w.tmp, flush=True)
time.sleep(600)
"""
SYNTH_SMALL = ["--episodes", "1", "--size", "23x21", "--length", "20", "--quiet", "--force"]


def test_a_killed_data_synth_leaves_a_part_the_next_removes_and_a_running_one_is_named(tmp_path, capsys):
    """A writer killed with SIGKILL leaves its .part (nothing can remove it then); the next synth
    to the same -o removes it and says so.  One still running is named as running, not touched."""
    out = tmp_path / "d.h5"
    import sys
    writer = subprocess.Popen([sys.executable, "-c", _SLEEPING_WRITER, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        part = writer.stdout.readline().strip()
        assert os.path.isfile(part) and os.path.basename(part).startswith(".d.h5.tmp-"), part
        assert main(["data", "synth", "-o", str(out), *SYNTH_SMALL]) == 0
        said = capsys.readouterr().out
        assert "in progress" in said and part in said, said
        assert os.path.isfile(part)                         # a running writer's file is left alone
    finally:
        writer.kill()
        writer.wait()
    assert main(["data", "synth", "-o", str(out), *SYNTH_SMALL]) == 0
    said = capsys.readouterr().out
    assert f"removed {part}" in said, said
    assert sorted(os.listdir(tmp_path)) == ["d.h5"]


_SLEEPING_EXPORT = """
import sys, tempfile, time, os
from pbdcae_gen.common.atomic import temporary_prefix
out = sys.argv[1]
print(tempfile.mkdtemp(prefix=temporary_prefix(out), dir=os.path.dirname(out)), flush=True)
time.sleep(600)
"""


def test_an_export_names_another_running_export_as_running(world, tmp_path, capsys):
    """Of two racing exports, the winner said the other's temporary 'is left from an earlier
    interrupted export' though that export was still running."""
    import sys
    out = tmp_path / "hls"
    other = subprocess.Popen([sys.executable, "-c", _SLEEPING_EXPORT, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        tmp = other.stdout.readline().strip()
        assert main(["export", str(world / "m.pbb"), "-o", str(out), "--vectors", "1"]) == 0
        said = capsys.readouterr().out
        assert f"another export of {out} is in progress" in said and "interrupted" not in said, said
        assert os.path.isdir(tmp)
    finally:
        other.kill()
        other.wait()
    assert main(["export", str(world / "m.pbb"), "-o", str(out), "--vectors", "1", "--force"]) == 0
    assert f"removed {tmp}, left from an earlier interrupted export" in capsys.readouterr().out
    assert os.listdir(tmp_path) == ["hls"]


def _allocated(path) -> int:
    """Bytes `path` takes on a tmpfs (whole 4 KiB pages per file)."""
    files = [path] if os.path.isfile(path) else [os.path.join(dp, f) for dp, _, fs in os.walk(path) for f in fs]
    return sum(-(-os.path.getsize(f) // 4096) * 4096 for f in files)


def _frames_folder(root):
    ep = root / "ep0"
    ep.mkdir(parents=True)
    for k in range(4):
        Image.fromarray(np.full((23, 21, 3), 40 * k, np.uint8)).save(ep / f"img_{k:03d}.png")
    (ep / "joints.csv").write_text(",".join(["frame", *JOINT_NAMES, "gripper"]) + "\n"
                                   + "".join(f"img_{k:03d}.png," + ",".join(["0"] * 12) + ",0\n" for k in range(4)))
    return root


WRITERS = {   # name: (argv with {root} the world, {out} the output, {frames} an episode folder; the output's name)
    "init": (("init", "--preset", "tiny", "-o", "{out}"), "m.pt"),
    "export": (("export", "{root}/lstm", "-o", "{out}", "--vectors", "1"), "hls"),
    "export-policy": (("export", "{root}/lstm", "--format", "policy", "-o", "{out}"), "pack"),
    "deploy": (("deploy", "{root}/board", "-o", "{out}", "--no-bitstream"), "dep"),
    "data-show": (("data", "show", "{root}/demos.h5", "-o", "{out}"), "sheet.png"),
    "eval-dcae": (("eval", "dcae", "{root}/run", "--data", "{root}/demos.h5", "-o", "{out}", "--max-frames", "8"), "ev"),
    "eval-lstm": (("eval", "lstm", "{root}/lstm", "--data", "{root}/demos.h5", "-o", "{out}", "--quiet"), "evl"),
    "rollout": (("rollout", "--policy", "{root}/lstm", "--episodes", "1", "--steps", "3", "-o", "{out}", "--quiet"),
                "roll"),
    "data-import-frames": (("data", "import", "frames", "{frames}", "-o", "{out}"), "i.h5"),
    "export-qonnx": (("export", "{root}/m.pbb", "--format", "qonnx", "-o", "{out}"), "m.onnx"),
    "data-export-lerobot": (("data", "export", "lerobot", "{root}/demos.h5", "-o", "{out}"), "lr"),
}


@pytest.fixture(scope="module")
def board_project(world):
    if not (world / "board").exists():
        assert main(["export", str(world / "lstm"), "-o", str(world / "board"), "--board", "zcu102",
                     "--vectors", "1"]) == 0
    return world / "board"


@pytest.mark.parametrize("when", ["first", "later"])
@pytest.mark.parametrize("writer", sorted(WRITERS))
def test_every_writer_on_a_full_tmpfs_names_its_output_and_leaves_nothing(world, board_project, tmp_path, tmpfs,
                                                                          capsys, writer, when):
    """A real full file system, at the first write (one 4 KiB page) and at a later one (half of
    what the output takes): one line naming the output and the disk, nothing left on it."""
    template, name = WRITERS[writer]
    frames = _frames_folder(tmp_path / "frames")

    def argv(out):
        return [a.format(root=world, out=out, frames=frames) for a in template]
    if when == "first":
        size = 4096
    else:
        probe = tmp_path / "probe" / name
        assert main(argv(probe)) == 0
        size = max(4096, _allocated(probe) // 2 // 4096 * 4096)
        if name.endswith(".h5"):              # demonstration files check the room per episode (1 MiB + frames)
            size += 1 << 20
    disk = tmpfs(size)
    out = disk / name
    rc, err = check_contract(argv(out), capsys, world, out)
    assert rc == 2 and str(out) in err and "No space left on device" in err, (writer, when, size, err)
    assert ".tmp-" not in err and ".part" not in err, err        # the output, not its temporary
    assert os.listdir(disk) == [], (writer, when, os.listdir(disk))


@pytest.mark.parametrize("writer", ["export", "deploy", "data-show", "init", "data-import-frames", "eval-dcae"])
def test_a_read_only_output_folder_is_named_as_the_output(world, board_project, tmp_path, tmpfs, capsys, writer):
    template, name = WRITERS[writer]
    frames = _frames_folder(tmp_path / "frames")
    out = tmpfs(1 << 20, ro=True) / name
    rc, err = check_contract([a.format(root=world, out=out, frames=frames) for a in template], capsys, world, out)
    assert rc == 2 and str(out) in err and "Read-only file system" in err and ".tmp-" not in err, (writer, err)


# ------------------------------------------------------------------ issue 25: a finished run resumed, DAgger's start
@pytest.mark.parametrize("run", ["run", "lstm"])
def test_resuming_a_finished_run_says_nothing_to_do_and_changes_nothing(world, tmp_path, capsys, run):
    """--resume with --epochs equal to the epochs already trained printed 'val PSNR nan dB' (or
    'loss nan') as if it had trained zero epochs."""
    shutil.copytree(world / run, tmp_path / run)
    epochs = str(torch.load(tmp_path / run / ("model.pt" if run == "run" else "lstm.pt"), weights_only=True,
                            map_location="cpu")["train_state"]["epoch"])
    if run == "run":
        argv = ["train", "dcae", "--data", world / "demos.h5", "-o", tmp_path / run, "--preset", "tiny",
                "--epochs", epochs, "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet", "--resume"]
    else:
        argv = ["train", "lstm", "--encoder", world / "run", "--data", world / "demos.h5", "-o", tmp_path / run,
                "--epochs", epochs, "--batch-size", "2", "--device", "cpu", "--quiet", "--resume"]
    before = snapshot(tmp_path / run)
    rc, err = check_contract(argv, capsys, world)
    assert rc == 0, err
    assert snapshot(tmp_path / run) == before


def test_resuming_a_finished_run_prints_one_line(world, tmp_path, capsys):
    shutil.copytree(world / "run", tmp_path / "run")
    capsys.readouterr()
    assert main(["train", "dcae", "--data", str(world / "demos.h5"), "-o", str(tmp_path / "run"), "--preset", "tiny",
                 "--epochs", "1", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet",
                 "--resume"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and "nothing to do (give --epochs > 1 to continue it)" in out and "nan" not in out, out


DAGGER = ["--episodes", "1", "--steps", "3", "--epochs", "1", "--quiet"]


@pytest.mark.parametrize("policy,data,word", [
    ("{root}/run", "{root}/demos.h5", "lstm.pt"),          # a DCAE run, not an LSTM run
    ("{root}/lstm", "{root}/missing.h5", "missing.h5"),
    ("{root}/lstm", "{root}/m.pt", "m.pt"),
])
def test_train_dagger_checks_its_start_before_writing_anything(world, tmp_path, capsys, policy, data, word):
    out = tmp_path / "dg"
    rc, err = check_contract(["train", "dagger", "--policy", policy.format(root=world), "--data",
                              data.format(root=world), "-o", out, *DAGGER], capsys, world, out)
    assert rc == 2 and word in err, err


@pytest.mark.parametrize("text", ["{oops", "[1, 2]", '{"format": "pbdcae-dagger", "rounds": 3}'])
def test_train_dagger_refuses_a_broken_state_file_in_one_line(world, tmp_path, capsys, text):
    out = tmp_path / "dg"
    out.mkdir()
    (out / "dagger.json").write_text(text)
    rc, err = check_contract(["train", "dagger", "--policy", world / "lstm", "--data", world / "demos.h5", "-o", out,
                              *DAGGER, "--resume"], capsys, world)
    assert rc == 2 and "dagger.json" in err, err
    assert (out / "dagger.json").read_text() == text


def test_train_dagger_resumes_a_round_whose_training_finished_unrecorded(world, tmp_path, capsys):
    """Killed after a round's LSTM wrote its last checkpoint, before dagger.json recorded it:
    --resume takes the finished training as done (it was 'nothing to do' once that became one)."""
    out = tmp_path / "dg"
    assert main(["train", "dagger", "--policy", str(world / "lstm"), "--data", str(world / "demos.h5"),
                 "-o", str(out), *DAGGER]) == 0
    state = json.loads((out / "dagger.json").read_text())
    state["rounds"][0]["trained"] = False
    state.pop("result")
    (out / "dagger.json").write_text(json.dumps(state))
    assert main(["train", "dagger", "--policy", str(world / "lstm"), "--data", str(world / "demos.h5"),
                 "-o", str(out), *DAGGER, "--resume"]) == 0
    assert json.loads((out / "dagger.json").read_text())["rounds"][0]["trained"] is True


def test_train_lstm_on_data_in_a_read_only_folder(world, tmp_path, tmpfs, capsys):
    """The feature cache was written beside the data (<data>.features/): a read-only data folder
    failed the run, and a writable one got a folder it never asked for."""
    ro = tmpfs(8 << 20)
    shutil.copy(world / "demos.h5", ro / "demos.h5")
    assert subprocess.run(["mount", "-o", "remount,ro", str(ro)], capture_output=True).returncode == 0
    argv = ["train", "lstm", "--encoder", world / "run", "--epochs", "1", "--batch-size", "2", "--device", "cpu",
            "--quiet"]
    rc, err = check_contract(argv + ["--data", ro / "demos.h5", "-o", tmp_path / "l"], capsys, ro, tmp_path / "l")
    assert rc == 0 and (tmp_path / "l" / "lstm.pt").is_file(), err
    mine = tmp_path / "data"
    mine.mkdir()
    shutil.copy(world / "demos.h5", mine / "demos.h5")
    rc, err = check_contract(argv + ["--data", mine / "demos.h5", "-o", tmp_path / "l2"], capsys, world)
    assert rc == 0 and os.listdir(mine) == ["demos.h5"], (err, os.listdir(mine))


# ------------------------------------------------------------------ issue 25: data import and init with corrupted inputs
HEADER = ",".join(["frame", *JOINT_NAMES, "gripper"])
ROW = "img_{k:03d}.png," + ",".join(["0"] * 12) + ",0"
IMPORT_FRAMES_CASES = {   # name: (what to do to the episode folder ep0 of 4 frames, must it be refused)
    "png-empty": (lambda ep: (ep / "img_001.png").write_bytes(b""), True),
    "png-truncated": (lambda ep: (ep / "img_001.png").write_bytes((ep / "img_001.png").read_bytes()[:40]), True),
    "png-random": (lambda ep: (ep / "img_002.png").write_bytes(os.urandom(300)), True),
    "png-is-text": (lambda ep: (ep / "img_000.png").write_text("not an image\n"), True),
    "png-is-folder": (lambda ep: ((ep / "img_003.png").unlink(), (ep / "img_003.png").mkdir()), True),
    "png-grey-16bit": (lambda ep: Image.fromarray(np.full((23, 21), 999, np.uint16)).save(ep / "img_001.png"), False),
    "png-huge": (lambda ep: Image.new("RGB", (5000, 10)).save(ep / "img_001.png"), False),
    "csv-empty": (lambda ep: (ep / "joints.csv").write_bytes(b""), True),
    "csv-header-only": (lambda ep: (ep / "joints.csv").write_text(HEADER + "\n"), True),
    "csv-binary": (lambda ep: (ep / "joints.csv").write_bytes(os.urandom(200)), True),
    "csv-missing-column": (lambda ep: (ep / "joints.csv").write_text(
        HEADER.rsplit(",", 1)[0] + "\n" + "".join(ROW.format(k=k).rsplit(",", 1)[0] + "\n" for k in range(4))), True),
    "csv-text-value": (lambda ep: (ep / "joints.csv").write_text(
        HEADER + "\n" + "".join(ROW.format(k=k).replace(",0,", ",abc,", 1) + "\n" for k in range(4))), True),
    "csv-nan": (lambda ep: (ep / "joints.csv").write_text(
        HEADER + "\n" + "".join(ROW.format(k=k).replace(",0,", ",nan,", 1) + "\n" for k in range(4))), True),
    "csv-short-row": (lambda ep: (ep / "joints.csv").write_text(
        HEADER + "\n" + "".join(ROW.format(k=k) + "\n" for k in range(3)) + "img_003.png,1,2\n"), True),
    "csv-unknown-frame": (lambda ep: (ep / "joints.csv").write_text(
        HEADER + "\n" + "".join(ROW.format(k=k + 7) + "\n" for k in range(4))), True),
    "csv-is-folder": (lambda ep: ((ep / "joints.csv").unlink(), (ep / "joints.csv").mkdir()), True),
    "csv-1e400": (lambda ep: (ep / "joints.csv").write_text(
        HEADER + "\n" + "".join(ROW.format(k=k).replace(",0,", ",1e400,", 1) + "\n" for k in range(4))), True),
    "no-episode": (lambda ep: shutil.rmtree(ep), True),
}


@pytest.mark.parametrize("case", sorted(IMPORT_FRAMES_CASES))
def test_data_import_frames_with_corrupted_folders_and_csvs(tmp_path, capsys, case):
    edit, refused = IMPORT_FRAMES_CASES[case]
    root = _frames_folder(tmp_path / "in")
    edit(root / "ep0")
    out = tmp_path / "o.h5"
    rc, err = check_contract(["data", "import", "frames", root, "-o", out, "--size", "23x21"], capsys, root, out)
    if refused:
        assert rc == 2, (case, "silently accepted")
    else:
        assert rc == 0 or "img_001.png" in err, (case, err)


def _bag(tmp_path, ros=1):
    rng = np.random.default_rng(0)
    names = [f"j{k}" for k in range(12)]
    images = [(10.0 + t, rng.integers(0, 256, size=(24, 32, 3), dtype=np.uint8)) for t in np.arange(0, 0.5, 1 / 30)]
    joints = [(10.0 + t, np.full(12, 0.1 + t)) for t in np.arange(-0.1, 0.6, 0.01)]
    bag = tmp_path / "in" / ("b.bag" if ros == 1 else "b2")
    bag.parent.mkdir(exist_ok=True)
    write_bag(bag, ros, images, joints, [(9.9, 0.0)], names)
    return bag, names


@pytest.mark.parametrize("cut", ["zero", "header", "third", "two-thirds", "last-byte", "random-middle"])
def test_data_import_rosbag_with_truncated_chunks_is_refused_in_one_line(tmp_path, capsys, cut):
    bag, names = _bag(tmp_path)
    data = bag.read_bytes()
    n = len(data)
    if cut == "random-middle":
        data = data[: n // 2] + os.urandom(64) + data[n // 2 + 64:]
    else:
        data = data[: {"zero": 0, "header": 13, "third": n // 3, "two-thirds": 2 * n // 3, "last-byte": n - 1}[cut]]
    bag.write_bytes(data)
    out = tmp_path / "o.h5"
    rc, err = check_contract(["data", "import", "rosbag", bag, "-o", out, "--image-topic", "/head_camera/image_raw",
                              "--joint-topic", "/joint_states", "--joint-names", ",".join(names)],
                             capsys, bag.parent, out)
    assert rc == 2 and "b.bag" in err, (cut, rc, err)


@pytest.mark.parametrize("argv,word", [
    (("init", "--preset", "tiny", "-o", "{tmp}"), "already exists"),                     # a folder
    (("init", "--preset", "tiny", "-o", "{tmp}", "--force"), "Is a directory"),
    (("init", "--preset", "tiny", "-o", "{tmp}/dangling"), "a symbolic link (to"),
    (("init", "--preset", "tiny", "-o", "{tmp}/dangling", "--force"), "a symbolic link (to"),
    (("init", "--preset", "tiny", "-o", "{tmp}/file.pt/m.pt"), "file.pt is a file, not a folder"),
    (("init", "--preset", "nonesuch", "-o", "{tmp}/m.pt"), "--preset"),
    (("init", "--preset", "tiny", "--variant", "xx", "-o", "{tmp}/m.pt"), "--variant"),
])
def test_init_with_bad_outputs_is_one_line(tmp_path, capsys, argv, word):
    (tmp_path / "file.pt").write_bytes(b"mine")
    os.symlink(tmp_path / "nowhere", tmp_path / "dangling")
    rc, err = check_contract([a.format(tmp=tmp_path) for a in argv], capsys, tmp_path / "no-inputs")
    assert rc == 2 and word in err, err
    assert (tmp_path / "file.pt").read_bytes() == b"mine" and os.path.islink(tmp_path / "dangling")


# ------------------------------------------------------------------ issue 25: create-or-fail training checkpoints
@pytest.mark.parametrize("trainer", ["dcae", "lstm"])
def test_a_checkpoint_another_writer_made_after_the_start_check_is_not_replaced(world, tmp_path, capsys,
                                                                                monkeypatch, trainer):
    """A new run checked that its checkpoint did not exist, then replaced whatever appeared there
    meanwhile (os.replace); its first checkpoint is now create-or-fail, as exports are."""
    import pbdcae_gen.motion.train as lstm_train
    import pbdcae_gen.vision.train as dcae_train
    module, name = (dcae_train, "model.pt") if trainer == "dcae" else (lstm_train, "lstm.pt")
    real = module.write_run_settings

    def and_another_writer(s, settings):          # the other writer's checkpoint lands after the check
        real(s, settings)
        with open(os.path.join(s.output, name), "wb") as f:
            f.write(b"the other writer's checkpoint")
    monkeypatch.setattr(module, "write_run_settings", and_another_writer)
    out = tmp_path / "run"
    if trainer == "dcae":
        argv = ["train", "dcae", "--data", world / "demos.h5", "-o", out, "--preset", "tiny", "--epochs", "1",
                "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet"]
    else:
        argv = ["train", "lstm", "--encoder", world / "run", "--data", world / "demos.h5", "-o", out,
                "--epochs", "1", "--batch-size", "2", "--device", "cpu", "--quiet"]
    rc, err = check_contract(argv, capsys, world)
    assert rc == 2 and f"{out / name}: already exists" in err and "--force" in err, err
    assert (out / name).read_bytes() == b"the other writer's checkpoint"
    assert not [n for n in os.listdir(out) if n.startswith(".")]
    monkeypatch.undo()
    rc, err = check_contract(argv + ["--force"], capsys, world)        # --force still restarts it
    assert rc == 0 and load_checkpoint(str(out))[1]["epoch"] == 1 if trainer == "dcae" else rc == 0, err


@pytest.mark.parametrize("trainer", ["dcae", "lstm"])
def test_a_second_run_in_a_folder_another_run_holds_is_refused_at_once(world, tmp_path, capsys, trainer):
    """Two fresh runs in one folder both wrote run.json before the first checkpoint decided which
    won; a run now holds the folder's .run.lock (flock) from start to end, so the second -- fresh,
    --force or --resume -- is one line at once, and the folder is left as the holder has it."""
    import fcntl
    name = "model.pt" if trainer == "dcae" else "lstm.pt"
    out = tmp_path / "run"
    if trainer == "dcae":
        argv = ["train", "dcae", "--data", world / "demos.h5", "-o", out, "--preset", "tiny",
                "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet", "--epochs"]
    else:
        argv = ["train", "lstm", "--encoder", world / "run", "--data", world / "demos.h5", "-o", out,
                "--batch-size", "2", "--device", "cpu", "--quiet", "--epochs"]

    def held():                                   # the other run: its lock, as the trainer takes it
        out.mkdir(exist_ok=True)
        fd = os.open(out / ".run.lock", os.O_RDWR | os.O_CREAT)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return fd

    # --resume of a folder that is not there: refused, and the folder its lock made goes again
    rc, err = check_contract(argv + ["1", "--resume"], capsys, world, out)
    assert rc == 2 and "cannot resume" in err and not out.exists(), err
    fd = held()
    rc, err = check_contract(argv + ["1"], capsys, world)
    assert rc == 2 and "another training run is in progress" in err and str(out) in err, err
    assert os.listdir(out) == [".run.lock"]
    os.close(fd)
    rc, err = check_contract(argv + ["1"], capsys, world)              # the lock let go: it runs
    assert rc == 0, err
    assert not (out / ".run.lock").exists()                            # and leaves no lock behind
    before = {n: (out / n).read_bytes() for n in sorted(os.listdir(out)) if (out / n).is_file()}
    fd = held()
    for extra in (["1", "--force"], ["2", "--resume"]):
        rc, err = check_contract(argv + extra, capsys, world)
        assert rc == 2 and "another training run is in progress" in err, (extra, err)
    os.close(fd)
    os.unlink(out / ".run.lock")
    assert {n: (out / n).read_bytes() for n in sorted(os.listdir(out)) if (out / n).is_file()} == before
    assert name in before


# ------------------------------------------------------------------ issue 25: the deploy folder's run_policy.py
@pytest.fixture(scope="module")
def deploy_folder(world, board_project):
    dep = world / "deployed"
    if not dep.exists():
        assert main(["deploy", str(board_project), "-o", str(dep), "--no-bitstream"]) == 0
    return dep


def _edit_episode(src, dst, what):
    """A copy of src whose first episode's frames, joints or gripper are bad in one way."""
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        g = f["episodes"][sorted(f["episodes"])[0]]
        if what in ("nan-joints", "inf-gripper"):
            field = "joints" if what == "nan-joints" else "gripper"
            a = g[field][()]
            a[3, 0] = np.nan if what == "nan-joints" else np.inf
            g[field][...] = a
            return
        fr, j, gr = g["frames"][()], g["joints"][()], g["gripper"][()]
        del g["frames"], g["joints"], g["gripper"]
        if what == "rgba":
            fr = np.concatenate([fr, fr[..., :1]], axis=-1)
        elif what == "float-frames":
            fr = fr.astype(np.float32)
        elif what == "one-frame":
            fr, j, gr = fr[:1], j[:1], gr[:1]
        elif what == "short-joints":
            j = j[:-1]
        elif what == "joints-columns":
            j = j[:, :5]
        elif what == "gripper-flat":
            gr = gr[:, 0]
        g["frames"], g["joints"], g["gripper"] = fr, j, gr


RUN_POLICY_FOLDER_CASES = {   # name: (what to do to the deploy folder, what the one line must name)
    "no-bundle": (lambda d: os.unlink(d / "bundle.pbb"), "bundle.pbb"),
    "bundle-truncated": (lambda d: (d / "bundle.pbb").write_bytes((d / "bundle.pbb").read_bytes()[:200]),
                         "bundle.pbb"),
    "deploy-json-broken": (lambda d: (d / "deploy.json").write_text("{oops"), "deploy.json"),
    "deploy-json-list": (lambda d: (d / "deploy.json").write_text("[1, 2]"), "deploy.json"),
    "deploy-json-missing": (lambda d: os.unlink(d / "deploy.json"), "deploy.json"),
    "lstm-empty": (lambda d: (d / "host" / "lstm.npz").write_bytes(b""), "lstm.npz"),
    "lstm-random": (lambda d: (d / "host" / "lstm.npz").write_bytes(os.urandom(512)), "lstm.npz"),
    "lstm-missing": (lambda d: os.unlink(d / "host" / "lstm.npz"), "lstm.npz"),
}
RUN_POLICY_DATA_CASES = {   # name: (_edit_episode's edit): what the one line must say
    "nan-joints": "joints has 1 NaN/inf",
    "inf-gripper": "gripper has 1 NaN/inf",
    "rgba": "frames have shape",
    "float-frames": "frames are float32, expected uint8",
    "one-frame": "1 frame(s), expected at least 2",
    "short-joints": "one row per frame",
    "joints-columns": "one row per frame",
    "gripper-flat": "one value per frame",
}
RUN_POLICY_USAGE_CASES = {
    "steps-abc": (["--steps", "abc"], "--steps"),
    "steps-0": (["--steps", "0"], "--steps"),
    "threads-0": (["--threads", "0"], "--threads"),
    "no-source": ([], "--camera"),
    "episode-99": (["--episode", "99"], "episode 99 out of range"),
    "data-is-text": (["--data", "{text}"], "not a readable demonstration file"),
    "data-missing": (["--data", "{missing}"], "missing.h5"),
}


def _run_policy_contract(dep, args, inputs):
    """run_policy.py keeps pbdcae-gen's contract: one line 'run_policy: error: ...', exit 2, no
    traceback, the deploy folder and the data byte-identical afterwards."""
    before = {str(p): snapshot(p) if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs}
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}       # the folder alone, as on the board
    env["PYTHONDONTWRITEBYTECODE"] = "1"      # Python's byte code is not the script's output
    p = subprocess.run([sys.executable, "run_policy.py", *map(str, args)], cwd=dep, capture_output=True, text=True,
                       env=env)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in p.stderr, p.stderr
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("run_policy: error: "), (p.returncode, p.stderr)
    after = {str(p): snapshot(p) if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest() for p in inputs}
    assert after == before, "inputs changed"
    return lines[0][len("run_policy: error: "):]


@pytest.mark.parametrize("case", sorted(RUN_POLICY_FOLDER_CASES))
def test_run_policy_with_a_damaged_deploy_folder_is_one_line(world, deploy_folder, tmp_path, case):
    edit, word = RUN_POLICY_FOLDER_CASES[case]
    dep = tmp_path / "dep"
    shutil.copytree(deploy_folder, dep)
    edit(dep)
    said = _run_policy_contract(dep, ["--backend", "golden", "--steps", "2", "--data", world / "demos.h5"],
                                [dep, world / "demos.h5"])
    assert word in said, said


@pytest.mark.parametrize("case", sorted(RUN_POLICY_DATA_CASES))
def test_run_policy_refuses_the_data_pbdcae_gen_run_refuses_with_the_same_line(world, deploy_folder, board_project,
                                                                              tmp_path, capsys, case):
    """One validation for both (pbdcae_board/episode.py): the same file, the same problem."""
    bad = tmp_path / "bad.h5"
    _edit_episode(world / "demos.h5", bad, case)
    said = _run_policy_contract(deploy_folder, ["--backend", "golden", "--steps", "2", "--data", bad],
                                [deploy_folder, bad])
    assert RUN_POLICY_DATA_CASES[case] in said, said
    rc, err = check_contract(["run", "--policy", board_project, "--data", bad], capsys, tmp_path)
    assert rc == 2 and err.strip() == f"pbdcae-gen: error: {said}", (err, said)


@pytest.mark.parametrize("case", sorted(RUN_POLICY_USAGE_CASES))
def test_run_policy_usage_errors_are_one_line(world, deploy_folder, tmp_path, case):
    args, word = RUN_POLICY_USAGE_CASES[case]
    (tmp_path / "text.h5").write_text("not hdf5\n")
    args = [a.format(text=tmp_path / "text.h5", missing=tmp_path / "missing.h5") for a in args]
    if "--data" not in args and case != "no-source":
        args += ["--data", str(world / "demos.h5")]
    said = _run_policy_contract(deploy_folder, ["--backend", "golden", *args], [deploy_folder, world / "demos.h5"])
    assert word in said, said



# ------------------------------------------------------------------ issue 25: resumable writers on a full tmpfs
RESUMABLE = {   # name: (argv, the output's name, its state file, tmpfs bytes for a failure after some work)
    "train-lstm": (("train", "lstm", "--encoder", "{root}/run", "--data", "{root}/demos.h5", "-o", "{out}",
                    "--epochs", "3", "--batch-size", "2", "--device", "cpu", "--quiet"), "l", "lstm.pt",
                   # the first checkpoint fits, the next beside it does not
                   lambda world: os.path.getsize(world / "lstm" / "lstm.pt") * 3 // 2 + (16 << 10)),
    "train-dagger": (("train", "dagger", "--policy", "{root}/lstm", "--data", "{root}/demos.h5", "-o", "{out}",
                      "--rounds", "2", *DAGGER), "dg", "dagger.json", None),
    "recipe": (("recipe", "run", "paper", "-o", "{out}", "--scale", "ci", "--variants", "pb"), "rc", "recipe.json",
               lambda world: 4 << 20),    # the demonstrations fit, a later step's output does not
}


@pytest.mark.parametrize("when", ["first", "later"])
@pytest.mark.parametrize("writer", sorted(RESUMABLE))
def test_resumable_writers_on_a_full_tmpfs(world, tmp_path, tmpfs, capsys, writer, when):
    """A full disk at the first write leaves nothing (no run, DAgger or recipe folder); at a later
    one, the work done so far stays for --resume, with no temporary and a readable state file."""
    template, name, state, later_size = RESUMABLE[writer]

    def argv(out):
        return [a.format(root=world, out=out) for a in template]
    if when == "first":
        size = 4096
    elif later_size:
        size = later_size(world)
    else:
        probe = tmp_path / "probe" / name
        assert main(argv(probe)) == 0
        size = max(8192, _allocated(probe) * 2 // 3 // 4096 * 4096)
    disk = tmpfs(size)
    out = disk / name
    rc, err = check_contract(argv(out), capsys, world, out if when == "first" else None)
    assert rc == 2 and str(out) in err and "No space left on device" in err, (writer, when, size, err)
    assert ".tmp-" not in err and ".part" not in err and ".ckpt-" not in err, err
    if when == "first":
        assert os.listdir(disk) == [], (writer, os.listdir(disk))
        return
    left = [os.path.join(dp, f) for dp, _, fs in os.walk(out) for f in fs]
    assert not [f for f in left if os.path.basename(f).startswith(".")], left     # no partial temporary
    if state.endswith(".json"):
        doc = json.loads((out / state).read_text())
        assert doc["format"].startswith("pbdcae-"), state
        assert doc.get("done", doc.get("rounds")), (writer, "no work done before the disk filled", doc)
    else:
        assert torch.load(out / state, weights_only=True, map_location="cpu")["train_state"]["epoch"] >= 1


def test_eval_readback_on_a_full_tmpfs_names_its_output_and_leaves_nothing(world, tmp_path, tmpfs, capsys):
    """readback.json takes less than the one page a tmpfs holds at least: the disk is filled first."""
    scenes = tmp_path / "scenes.h5"              # the probe fits on 3+ training episodes
    synthesize(str(scenes), 6, seed=2, height=23, width=21, length=20, progress=False)
    disk = tmpfs(8192)
    fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)    # unbuffered: the disk fills here
    try:
        while os.write(fd, b"x" * 4096):
            pass
    except OSError:
        pass
    finally:
        os.close(fd)
    out = disk / "rb"
    rc, err = check_contract(["eval", "readback", world / "run", "--data", scenes, "-o", out], capsys, world, out)
    assert rc == 2 and str(out) in err and "No space left on device" in err, err
    assert os.listdir(disk) == ["filler"], os.listdir(disk)


# ------------------------------------------------------------------ outputs that are symbolic links
LINKED_WRITERS = {**WRITERS,
                  "train-ensemble": (("train", "ensemble", "{root}/lstm", "{root}/lstm2", "-o", "{out}"), "ens"),
                  "rollout-record": (("rollout", "--policy", "{root}/lstm", "--episodes", "1", "--steps", "3",
                                      "--record", "{out}", "--quiet"), "r.h5")}


def _takes_force(argv) -> bool:
    from pbdcae_gen.cli import parser
    from pbdcae_gen.cli.honoured import subparser_of
    words = tuple(argv[:2]) if argv[0] in ("data", "train", "eval", "bench", "recipe") else tuple(argv[:1])
    if argv[0] == "data" and argv[1] in ("import", "export"):
        words = tuple(argv[:2])
    return any(a.dest == "force" for a in subparser_of(parser(), words)._actions)


@pytest.mark.parametrize("writer", sorted(LINKED_WRITERS))
def test_an_output_that_is_a_symbolic_link_is_refused_and_its_target_untouched(world, board_project, tmp_path,
                                                                                 capsys, writer):
    """-o LINK (with --force where the writer takes it): refused in one line naming the link; the
    link and what it points to are as they were, and no temporary is left beside it."""
    if not (world / "lstm2").exists():
        shutil.copytree(world / "lstm", world / "lstm2")
    template, name = LINKED_WRITERS[writer]
    target = tmp_path / ("target" + os.path.splitext(name)[1])
    if "." in name:
        target.write_bytes(b"the target's own bytes")
    else:
        target.mkdir()
        (target / "keep.txt").write_text("the target's own file")
    link = tmp_path / name
    os.symlink(target, link)
    frames = None
    if any("{frames}" in a for a in template):
        (tmp_path / "in").mkdir()
        frames = _frames_folder(tmp_path / "in")
    argv = [a.format(root=world, out=link, frames=frames) for a in template]
    if _takes_force(argv):
        argv.append("--force")
    before = snapshot(tmp_path)
    rc, err = check_contract(argv, capsys, world, link)
    assert rc == 2 and "a symbolic link (to" in err and str(link) in err, (writer, err)
    assert os.readlink(link) == str(target) and snapshot(tmp_path) == before
    assert not [n for n in os.listdir(tmp_path) if ".tmp-" in n]


def test_publishing_over_a_link_replaces_the_link_not_its_target(tmp_path):
    """The library's folder publisher (export, deploy, packs, LeRobot) with replace: the link goes,
    the folder it pointed to stays whole; no temporary is left."""
    from pbdcae_gen.common.atomic import staged_dir
    target = tmp_path / "target"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    os.symlink(target, tmp_path / "L")
    os.symlink(tmp_path / "nowhere", tmp_path / "dangling")
    for out in ("L", "dangling"):
        with staged_dir(str(tmp_path / out), replace=True) as tmp:
            (tmp_path / tmp / "new.txt").write_text("new")
        assert not os.path.islink(tmp_path / out) and os.listdir(tmp_path / out) == ["new.txt"]
    assert os.listdir(target) == ["keep.txt"]
    assert sorted(os.listdir(tmp_path)) == ["L", "dangling", "target"]


# ------------------------------------------------------------------ options a mode would ignore
def _commands_with_modes():
    from pbdcae_gen.cli.honoured import TABLE
    return sorted(TABLE)


MODE_ARGV = {   # command -> the smallest argv of one mode (inputs need not exist: options are checked first)
    ("export",): lambda m: ["export", "M", "-o", "OUT", "--format", m],
    ("run",): lambda m: ["run", "--policy", "P", "--data", "D", "--backend", m],
    ("rollout",): lambda m: ["rollout", "--policy", "P", "--backend", m],
    ("data", "import"): lambda m: ["data", "import", m, "SRC", "-o", "OUT"],
    ("data", "synth"): lambda m: ["data", "synth", "-o", "OUT", "--world", m],
    ("train", "ensemble"): lambda m: ["train", "ensemble", "A", "B", "C", "-o", "OUT"]
    + (["--select", "2"] if m == "select" else []),
}


def _given(action) -> list[str]:
    """The option with a value other than its default, one the parser accepts."""
    import argparse
    flag = max(action.option_strings, key=len)
    if isinstance(action, argparse._StoreTrueAction):
        return [flag]
    if action.choices:
        return [flag, str(next(c for c in action.choices if c != action.default))]
    for value in ("2", "0.5", "conv1=1x1", "x"):
        try:
            parsed = action.type(value) if action.type else value
        except Exception:
            continue
        if parsed != action.default:
            return [flag, value]
    raise AssertionError(f"no value for {flag}")


def _unhonoured_cases():
    from pbdcae_gen.cli import parser
    from pbdcae_gen.cli.honoured import TABLE, subparser_of
    ap = parser()
    for path in _commands_with_modes():
        modes = TABLE[path]
        actions = {a.dest: a for a in subparser_of(ap, path)._actions}
        for mode in modes.modes:
            for dest, honouring in sorted(modes.only.items()):
                if mode not in honouring:
                    yield pytest.param(path, mode, dest, id=f"{' '.join(path)}:{mode}:{dest}")


def test_the_mode_table_names_every_option_of_its_commands():
    """Generated from the parser: every option of a command with modes is honoured by every mode
    or listed with the modes that honour it, and the table's modes are the parser's choices."""
    import argparse
    from pbdcae_gen.cli import parser
    from pbdcae_gen.cli.honoured import TABLE, subparser_of
    ap = parser()
    for path, modes in TABLE.items():
        dests = {a.dest for a in subparser_of(ap, path)._actions if a.dest != "help"}
        assert dests == set(modes.everywhere) | set(modes.only), (path, dests ^ (set(modes.everywhere) | set(modes.only)))
        assert not set(modes.everywhere) & set(modes.only), path
        selector = {("export",): "format", ("run",): "backend", ("rollout",): "backend", ("data", "import"): "kind",
                    ("data", "synth"): "world"}.get(path)
        if selector:
            choices = next(a.choices for a in subparser_of(ap, path)._actions if a.dest == selector)
            assert sorted(modes.modes) == sorted(choices), path
    # every other command whose behaviour one option picks has nothing to refuse: listed with why
    exempt = {("train", "dagger"): "every option serves every backend",
              ("data", "export"): "one kind", ("bench", "cpu"): "--isa is the point of the command"}
    todo = [((), ap)]
    while todo:
        path, p = todo.pop()
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                todo += [(path + (k,), sp) for k, sp in a.choices.items()]
            elif a.dest in ("format", "backend", "kind") and a.choices and path not in TABLE:
                assert path in exempt, (path, a.dest, "add it to cli/honoured.py's TABLE")


@pytest.mark.parametrize("path,mode,dest", list(_unhonoured_cases()))
def test_an_option_the_mode_does_not_honour_is_refused(tmp_path, capsys, path, mode, dest):
    from pbdcae_gen.cli import parser
    from pbdcae_gen.cli.honoured import subparser_of
    action = next(a for a in subparser_of(parser(), path)._actions if a.dest == dest)
    argv = MODE_ARGV[path](mode) + _given(action)
    rc, err = check_contract(argv, capsys, tmp_path, tmp_path / "OUT")
    flag = max(action.option_strings, key=len)
    assert rc == 2 and f"{flag}" in err and "used only with" in err, (argv, err)


# ------------------------------------------------------------------ silent acceptances found by hand
def test_contradicting_and_duplicate_inputs_are_refused(world, tmp_path, capsys):
    rc, err = check_contract(["export", world / "m.pbb", "-o", tmp_path / "h", "--board", "zcu102",
                              "--weights", "runtime", "--storage", "conv1=rom"], capsys, world, tmp_path / "h")
    assert rc == 2 and "--storage conv1=rom" in err and "--weights runtime" in err, err
    rc, err = check_contract(["train", "ensemble", world / "lstm", world / "lstm", "-o", tmp_path / "e"],
                             capsys, world, tmp_path / "e")
    assert rc == 2 and "named twice" in err, err
    rc, err = check_contract(["export", world / "demos.h5", "--format", "qonnx", "-o", tmp_path / "q.onnx"],
                             capsys, world, tmp_path / "q.onnx")
    assert rc == 2 and "HDF5" in err and "pickle" not in err, err
    fp = tmp_path / "fp.pt"
    assert main(["init", "--preset", "tiny", "--variant", "fp", "-o", str(fp)]) == 0
    rc, err = check_contract(["export", fp, "--format", "qonnx", "-o", tmp_path / "q.onnx"], capsys, tmp_path,
                             tmp_path / "q.onnx")
    assert rc == 2 and str(fp) in err and "--variant" not in err and "float encoder" in err, err
    rc, err = check_contract(["report", fp, "--fold", "conv1=2x2"], capsys, tmp_path)    # no plan to apply it to
    assert rc == 2 and "--fold conv1=2x2: a plan option" in err and "float encoder" in err, err


@pytest.mark.parametrize("crf", [-1, 64, "30", 30.0, True])
def test_export_lerobot_names_a_bad_crf_as_the_argument(world, tmp_path, crf):
    from pbdcae_gen.common.errors import PbdcaeError
    from pbdcae_gen.data.lerobot import export_lerobot
    with pytest.raises(PbdcaeError, match=r"^crf "):
        export_lerobot(str(world / "demos.h5"), str(tmp_path / "o"), crf=crf)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("field,value", [("total_episodes", 10 ** 12), ("total_frames", 10 ** 12),
                                         ("total_episodes", "3"), ("total_frames", -1)])
def test_lerobot_metadata_counts_are_checked_against_what_is_there(world, tmp_path, capsys, field, value):
    ds = tmp_path / "ds"
    assert main(["data", "export", "lerobot", str(world / "demos.h5"), "-o", str(ds)]) == 0
    info = json.loads((ds / "meta" / "info.json").read_text())
    info[field] = value
    (ds / "meta" / "info.json").write_text(json.dumps(info))
    rc, err = check_contract(["data", "import", "lerobot", ds, "-o", tmp_path / "back.h5", "--size", "23x21"],
                             capsys, ds, tmp_path / "back.h5")
    assert rc == 2 and "info.json" in err and field in err, err


@pytest.mark.parametrize("writer", ["eval-dcae", "eval-lstm", "rollout", "train-ensemble", "export-policy",
                                    "data-export-lerobot", "export"])
def test_a_file_where_an_output_folder_goes_is_named_as_such(world, board_project, tmp_path, capsys, writer):
    """-o FILE --force for a writer of a folder: one line saying the path is a file, the file kept."""
    if not (world / "lstm2").exists():
        shutil.copytree(world / "lstm", world / "lstm2")
    template, _ = LINKED_WRITERS[writer]
    out = tmp_path / "existing.txt"
    out.write_text("mine")
    argv = [a.format(root=world, out=out) for a in template]
    if _takes_force(argv):
        argv.append("--force")
    rc, err = check_contract(argv, capsys, world, out)
    assert rc == 2 and ("is not a folder" in err or "is a file" in err) and "File exists" not in err, (writer, err)
    assert out.read_text() == "mine"


LSTM_SMALL = ("train", "lstm", "--encoder", "{root}/run", "--data", "{root}/demos.h5", "-o", "{out}", "--epochs", "1",
              "--batch-size", "2", "--device", "cpu", "--quiet")
DCAE_SMALL = ("train", "dcae", "--data", "{root}/demos.h5", "-o", "{out}", "--preset", "tiny", "--epochs", "1",
              "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet")


@pytest.mark.parametrize("base,extra,needs", [
    (LSTM_SMALL, ("--plan-ridge", "5"), "--plan-head"), (LSTM_SMALL, ("--chunk-weight", "2"), "--chunk N > 0"),
    (LSTM_SMALL, ("--event-window", "3"), "--event-weight > 0"),
    (LSTM_SMALL, ("--lr-min", "1e-5"), "--lr-schedule cosine"), (DCAE_SMALL, ("--lr-min", "1e-5"), "--lr-schedule cosine"),
    (DCAE_SMALL, ("--aux-ahead", "3"), "--aux-weight > 0"), (DCAE_SMALL, ("--aux-target", "held"), "--aux-weight > 0"),
    (DCAE_SMALL, ("--aux-frames", "4"), "--aux-weight > 0"),
], ids=lambda v: "-".join(v) if isinstance(v, tuple) and len(v) == 2 else None)
def test_a_setting_the_run_would_not_use_is_refused(world, tmp_path, capsys, base, extra, needs):
    """A training option that depends on another (its weight, its schedule, its head) given without
    it: one line naming both, before the run folder exists."""
    out = tmp_path / "r"
    rc, err = check_contract([a.format(root=world, out=out) for a in base] + list(extra), capsys, world, out)
    assert rc == 2 and extra[0] in err and f"used only with {needs}" in err, err
