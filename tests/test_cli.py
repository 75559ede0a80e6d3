"""pbdcae-gen end to end in a temp dir, and its handling of bad input."""
import argparse
import ast
import dataclasses
import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pbdcae_gen.cli import _as_flags, main, parser
from pbdcae_gen.cli.settings import fields_without_flags, settings_from
from pbdcae_gen.motion.dagger import DaggerSettings
from pbdcae_gen.motion.train import LstmSettings
from pbdcae_gen.vision.checkpoint import load_checkpoint, save_checkpoint
from pbdcae_gen.vision.train import TrainSettings

from conftest import get_model


def run(*args, cwd):
    proc = subprocess.run([sys.executable, "-m", "pbdcae_gen.cli", *args], cwd=cwd, capture_output=True, text=True)
    return proc.returncode, proc.stdout, proc.stderr


def assert_clean_error(rc, err, *needles):
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pbdcae-gen: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.mark.csim
def test_init_export_csim(tmp_path):
    rc, out, err = run("init", "--preset", "tiny", "--seed", "1", "-o", "m.pt", cwd=tmp_path)
    assert rc == 0, err
    rc, out, err = run("export", "m.pt", "-o", "build/hls", "--fold", "conv2=7x5", cwd=tmp_path)
    assert rc == 0, err
    assert "estimate" in out and "conv2       7     5" in out
    for f in ("run_hls.tcl", "README.md", "project.json", "bundle.pbb", "src/pbdcae_encoder.cpp",
              "src/layers.cpp", "src/config.h", "src/weights/fc1_rom.h", "src/weights/fc1_pe0.inc",
              "src/weights/fc1_thresholds.inc", "src/weights/fc2_rom.h", "src/weights/fc2_pe0.inc", "src/kernels/mvau.h", "tb/tb_main.cpp", "tb/vectors/index.txt"):
        assert (tmp_path / "build/hls" / f).is_file(), f
    tcl = (tmp_path / "build/hls/run_hls.tcl").read_text()
    assert "xczu9eg-ffvb1156-2-e" in tcl and "csynth_design" in tcl and "export_design -format ip_catalog" in tcl
    rc, out, err = run("csim", "build/hls", "--frames", "5", cwd=tmp_path)
    assert rc == 0, out + err
    assert "bit-exact at every layer boundary" in out and "4 passed, 0 failed" in out
    # an existing output folder is refused without --force, replaced with it
    rc, out, err = run("export", "m.pt", "-o", "build/hls", cwd=tmp_path)
    assert_clean_error(rc, err, "already exists", "--force")
    rc, out, err = run("export", "m.pt", "-o", "build/hls", "--force", cwd=tmp_path)
    assert rc == 0, err
    assert not [p for p in os.listdir(tmp_path / "build") if p.startswith(".")]


def test_report_paper_table_one(tmp_path):
    save_checkpoint(get_model("paper"), str(tmp_path / "p.pt"))
    rc, out, err = run("report", "p.pt", cwd=tmp_path)
    assert rc == 0, err
    rows = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.strip()}
    assert rows["Conv1"][-4:] == ["3.38", "KB", "0.105", "KB"]
    assert rows["FC1"][-4:] == ["50.2", "MB", "1.57", "MB"]
    assert rows["FC2"][-4:] == ["256", "KB", "8.00", "KB"]
    assert rows["LSTM2"][-4:] == ["316", "KB", "316", "KB"]
    assert rows["Total"][-4:] == ["51.3", "MB", "2.20", "MB"]
    fps = float(out.split("frame period:")[1].split("(")[1].split()[0])
    assert fps >= 30, "default folding must reach 30 fps (cycle model)"
    assert "cycle model" in out and "(trip count)" in out and "BRAM36 (estimate)" in out


def test_bad_checkpoints(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"\x00garbage" * 10)
    rc, _, err = run("export", "junk.pt", "-o", "out", cwd=tmp_path)
    assert_clean_error(rc, err, "junk.pt")
    assert not (tmp_path / "out").exists()

    # a pickle that would run code is refused and never run
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    with open(tmp_path / "evil.pt", "wb") as fh:
        pickle.dump({"format": "pbdcae-checkpoint", "x": Evil()}, fh)
    torch.save({"payload": Evil()}, tmp_path / "evil2.pt")
    for name in ("evil.pt", "evil2.pt"):
        rc, _, err = run("export", name, "-o", "out", cwd=tmp_path)
        assert_clean_error(rc, err, name)
        assert not marker.exists(), "the checkpoint's code was executed"

    model = get_model("tiny")
    save_checkpoint(model, str(tmp_path / "ok.pt"))
    payload = torch.load(tmp_path / "ok.pt", weights_only=True)

    other = dict(payload, config=dict(payload["config"], conv_channels=[6, 7]))
    torch.save(other, tmp_path / "arch.pt")
    rc, _, err = run("export", "arch.pt", "-o", "out", cwd=tmp_path)
    assert_clean_error(rc, err, "arch.pt", "convs.0.weight", "shape")

    extra = dict(payload, state_dict=dict(payload["state_dict"], **{"convs.0.bias": torch.zeros(5)}))
    torch.save(extra, tmp_path / "extra.pt")
    rc, _, err = run("export", "extra.pt", "-o", "out", cwd=tmp_path)
    assert_clean_error(rc, err, "unsupported layer", "convs.0.bias")

    for key in ("convs.1.weight", "fcs.0.bn.running_var"):
        sd = dict(payload["state_dict"])
        sd[key] = sd[key].clone()
        sd[key].view(-1)[0] = float("nan")
        torch.save(dict(payload, state_dict=sd), tmp_path / "nan.pt")
        rc, _, err = run("export", "nan.pt", "-o", "out", cwd=tmp_path)
        assert_clean_error(rc, err, key, "NaN")
    assert not (tmp_path / "out").exists()


def test_bad_folding_and_fp_variant(tmp_path):
    save_checkpoint(get_model("tiny"), str(tmp_path / "ok.pt"))
    rc, _, err = run("export", "ok.pt", "-o", "out", "--fold", "conv2=3x5", cwd=tmp_path)
    assert_clean_error(rc, err, "conv2", "PE=3", "7 output channels")
    rc, _, err = run("export", "ok.pt", "-o", "out", "--fold", "conv2=7x2", cwd=tmp_path)
    assert_clean_error(rc, err, "conv2", "SIMD=2", "5 lanes")
    rc, _, err = run("export", "ok.pt", "-o", "out", "--fold", "conv9=1x1", cwd=tmp_path)
    assert_clean_error(rc, err, "conv9")
    rc, _, err = run("export", "ok.pt", "-o", "out", "--fold", "conv2", cwd=tmp_path)
    assert_clean_error(rc, err, "LAYER=PExSIMD")
    rc, _, err = run("init", "--preset", "tiny", "--variant", "fp", "-o", "fp.pt", cwd=tmp_path)
    assert rc == 0
    rc, _, err = run("export", "fp.pt", "-o", "out", cwd=tmp_path)
    assert_clean_error(rc, err, "fp.pt: variant fp", "float encoder")
    assert not (tmp_path / "out").exists()


def test_checkpoint_roundtrip(tmp_path):
    model = get_model("tiny")
    save_checkpoint(model, str(tmp_path / "a.pt"), {"note": "x"})
    loaded, meta = load_checkpoint(str(tmp_path / "a.pt"))
    assert meta == {"note": "x"}
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k])


def test_report_and_export_from_bundle(tmp_path):
    from golden import write_bundle
    from pbdcae_gen.vision.export import model_to_bundle
    write_bundle(model_to_bundle(get_model("small")), str(tmp_path / "s.pbb"))
    rc, out, err = run("report", "s.pbb", cwd=tmp_path)
    assert rc == 0, err
    assert "Conv3" in out and "frame period:" in out
    rc, out, err = run("export", "s.pbb", "-o", "hls", "--vectors", "2", cwd=tmp_path)
    assert rc == 0, err
    idx = (tmp_path / "hls/tb/vectors/index.txt").read_text().splitlines()
    assert idx[0] == "frames 2 19 17 frames.u8"
    assert any(line.startswith("boundary conv3 ") for line in idx)


@pytest.mark.parametrize("cls,argv,api_only", [
    (TrainSettings, "train dcae --data d -o o", {"progress", "world_size"}),
    (LstmSettings, "train lstm --encoder e --data d -o o",
     {"progress", "dagger", "dagger_rounds", "dagger_weight", "dagger_gripper_weight", "hidden", "layers"}),
    (DaggerSettings, "train dagger --policy p --data d -o o", {"progress"}),
])
def test_settings_are_built_from_the_flags_by_field_name(cls, argv, api_only):
    """A training command's settings come from its flags by field name (cli/settings.py): every
    field with a flag takes the parsed value, and the fields without one are these, on purpose."""
    args = parser().parse_args(argv.split())
    assert fields_without_flags(cls, args) == api_only
    marks = {}
    for name in vars(args):
        if name in {f.name for f in dataclasses.fields(cls)}:
            marks[name] = object()            # a value no default can equal
            setattr(args, name, marks[name])
    s = settings_from(cls, args, progress=False)
    assert all(getattr(s, k) is v for k, v in marks.items())
    with pytest.raises(TypeError, match="no field 'progres'"):
        settings_from(cls, args, progres=False)


def test_library_errors_name_the_setting_and_the_cli_shows_its_flag(tmp_path, capsys):
    """One rule for messages about settings: the library names the field (true for API callers),
    the CLI shows that leading name as the flag the user typed (cli/__init__.py: _as_flags)."""
    from pbdcae_gen.cli import main
    from pbdcae_gen.common.errors import PbdcaeError
    from pbdcae_gen.common.training import check_common_settings
    s = TrainSettings(data="d.h5", output=str(tmp_path / "o"), epochs=1, batch_size=4, lr=1e-3, lr_min=0.5)
    with pytest.raises(PbdcaeError) as exc:
        check_common_settings(s)
    assert str(exc.value) == "lr_min 0.5: expected 0 <= lr_min <= lr (0.001)"
    rc = main(["train", "dcae", "--data", str(tmp_path / "d.h5"), "-o", str(tmp_path / "o"), "--epochs", "1",
               "--lr-min", "0.5", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("pbdcae-gen: error: --lr-min 0.5: expected"), err
    assert not (tmp_path / "o").exists()


def test_library_errors_through_main_show_the_flags(tmp_path, capsys):
    """Library errors that name fields (a leading one, and hints in backquotes) come out of the
    CLI with the flags the user typed."""
    save_checkpoint(get_model("tiny"), str(tmp_path / "ok.pt"))
    model = str(tmp_path / "ok.pt")
    cases = [(["--fold", "conv9=1x1"], "--fold conv9: no such conv/dense layer"),
             (["--fold", "conv2"], "--fold 'conv2': expected LAYER=PExSIMD"),
             (["--fold", "conv2=7x5", "--fold", "conv2=7x5"],
              "--fold 'conv2=7x5': layer conv2 is folded twice (already 7x5); give one --fold per layer"),
             (["--storage", "fc1=flash"], "--storage 'fc1=flash': expected LAYER=FORM"),
             (["--board", "nosuch"], "--board 'nosuch': unknown board"),
             (["--fifo-depth", "nosuch=4"], "--fifo-depth 'nosuch=4': no stream 'nosuch'"),
             (["--target-fps", "1e9"], "--target-fps 1e+09: beyond")]
    for argv, needle in cases:
        assert main(["report", model, *argv]) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith(f"pbdcae-gen: error: {needle}") and "`" not in err, err
    (tmp_path / "out").mkdir()
    assert main(["export", model, "-o", str(tmp_path / "out"), "--vectors", "1"]) == 2
    assert "already exists (use --force to replace it)" in capsys.readouterr().err


def test_as_flags_maps_leading_fields_switches_and_hints():
    ap = parser()
    assert _as_flags("event_weight -1.0: expected a finite number >= 0", ap) == \
        "--event-weight -1.0: expected a finite number >= 0"
    assert _as_flags("dense_only True: runs in one process", ap) == "--dense-only: runs in one process"
    assert _as_flags("fold conv2=1x1: slower than the 10 that `target_fps` 60 allows", ap) == \
        "--fold conv2=1x1: slower than the 10 that --target-fps 60 allows"
    assert _as_flags("x.pt: already exists (use `resume` to continue or `force` to restart)", ap) == \
        "x.pt: already exists (use --resume to continue or --force to restart)"
    assert _as_flags("hidden 64: `nosuch` stays", ap) == "hidden 64: `nosuch` stays"   # no such flag: as given


def _error_messages(path: Path):
    """(line, message text) of each exception raised in `path` with a literal message; an f-string's
    fields read as {}."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and node.exc.args:
            first = node.exc.args[0]
            parts = first.values if isinstance(first, ast.JoinedStr) else [first]
            text = "".join(p.value if isinstance(p, ast.Constant) and isinstance(p.value, str) else "{}"
                           for p in parts)
            if isinstance(first, (ast.JoinedStr, ast.Constant)):
                yield node.lineno, text


def test_library_error_messages_begin_with_fields_not_flags():
    """The rule of cli/__init__.py _as_flags: outside cli/ a message names the setting's field; a
    flag (--x) appears only in a hint that spells out a whole pbdcae-gen command."""
    root = Path(__file__).resolve().parents[1] / "pbdcae_gen"
    starts, inside = [], []
    for path in sorted(root.rglob("*.py")):
        if "cli" in path.relative_to(root).parts:
            continue
        for line, text in _error_messages(path):
            where = f"{path.relative_to(root.parent)}:{line}: {text[:80]}"
            if text.lstrip().startswith("--"):
                starts.append(where)
            elif re.search(r"--[a-z]", text) and "pbdcae-gen " not in text:
                inside.append(where)
    assert not starts, "\n".join(starts)
    assert not inside, "\n".join(inside)


def test_a_setting_has_one_flag_across_subcommands():
    """_as_flags finds a field's flag in whichever subcommand has it first: that is only right
    while no two subcommands spell one dest differently."""
    flags, todo = {}, [parser()]
    while todo:
        for action in todo.pop()._actions:
            if isinstance(action, argparse._SubParsersAction):
                todo.extend(action.choices.values())
            elif action.option_strings:
                flags.setdefault(action.dest, set()).add(max(action.option_strings, key=len))
    assert {d: f for d, f in flags.items() if len(f) > 1} == {}
