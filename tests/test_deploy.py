"""`pbdcae-gen deploy` and the deploy folder's run_policy.py, on a PC: the whole loop from the
folder with numpy, h5py and the C-sim module only (torch never imported); the checks on the
bitstream's hardware handoff; one preprocessing: training's, the PC's and the deploy folder's bytes."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from golden import read_bundle, run_encoder
from pbdcae_gen.cli import main
from pbdcae_gen.data.demofile import DemoFile
from pbdcae_gen.data.loader import FrameDataset
from pbdcae_gen.data.preprocess import to_model_input
from pbdcae_gen.data.synthesize import synthesize
from pbdcae_gen.hls import csim
from pbdcae_board import params
from pbdcae_board.fpga import FpgaEncoder, FpgaError
from pbdcae_gen.runtime.cpu_encoder import available_paths
from pbdcae_gen.runtime.policy import Policy

import fake_pynq
from test_cli import assert_clean_error, run

pytestmark = pytest.mark.csim

HWH = """<?xml version="1.0"?>
<EDKSYSTEM><MODULES>
  <MODULE INSTANCE="encoder" MODTYPE="pbdcae_encoder" VLNV="xilinx.com:hls:pbdcae_encoder:1.0"/>
  <MODULE INSTANCE="dma" MODTYPE="axi_dma" VLNV="xilinx.com:ip:axi_dma:7.1"/>
  <MODULE INSTANCE="pbdcae_id" MODTYPE="xlconstant"><PARAMETERS>
    <PARAMETER NAME="CONST_WIDTH" VALUE="32"/><PARAMETER NAME="CONST_VAL" VALUE="{id}"/>
  </PARAMETERS></MODULE>
</MODULES></EDKSYSTEM>
"""
HWH_ARCH = HWH.replace("</MODULES>", """  <MODULE INSTANCE="pbdcae_arch" MODTYPE="xlconstant"><PARAMETERS>
    <PARAMETER NAME="CONST_WIDTH" VALUE="32"/><PARAMETER NAME="CONST_VAL" VALUE="{arch}"/>
  </PARAMETERS></MODULE>
</MODULES>""")


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    root = tmp_path_factory.mktemp("deploy")
    synthesize(str(root / "demos.h5"), 3, seed=2, height=23, width=21, length=30, progress=False)
    assert main(["train", "dcae", "--data", str(root / "demos.h5"), "-o", str(root / "run"), "--preset", "tiny",
                 "--epochs", "1", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet"]) == 0
    assert main(["train", "lstm", "--encoder", str(root / "run"), "--data", str(root / "demos.h5"),
                 "-o", str(root / "lstm"), "--epochs", "2", "--batch-size", "2", "--device", "cpu", "--quiet"]) == 0
    assert main(["export", str(root / "lstm"), "-o", str(root / "hls"), "--board", "zcu102", "--vectors", "1"]) == 0
    assert main(["export", str(root / "lstm"), "-o", str(root / "hls-noboard"), "--vectors", "1"]) == 0
    return root


def fake_bit(part: str, payload: bytes = b"\xff" * 32 + bytes.fromhex("aa995566") + b"\x20" * 28) -> bytes:
    """A .bit file as Vivado's write_bitstream lays it out: preamble, fields a-d, e and its data."""
    def field(key: bytes, text: str) -> bytes:
        raw = text.encode() + b"\0"
        return key + len(raw).to_bytes(2, "big") + raw
    header = (bytes.fromhex("00090ff00ff00ff00ff0000001") + field(b"a", "pbdcae_wrapper;UserID=0XFFFFFFFF")
              + field(b"b", part.removeprefix("xc") if part.startswith("xc7") else part)
              + field(b"c", "date") + field(b"d", "time"))
    return header + b"e" + len(payload).to_bytes(4, "big") + payload


def _fake_bitstream(project, project_id=None):
    man = json.loads((project / "project.json").read_text())
    pid = project_id or "0x" + man["bundle_sha256"][:8].upper()
    (project / "bitstream").mkdir(exist_ok=True)
    (project / "bitstream" / "pbdcae.bit").write_bytes(fake_bit(man["part"]))
    (project / "bitstream" / "pbdcae.hwh").write_text(HWH_ARCH.format(id=pid, arch=man["arch_id"]))


def test_dry_run_folder_runs_the_whole_loop_without_torch(lab, tmp_path):
    rc, out, err = run("deploy", str(lab / "hls"), "-o", str(tmp_path / "dep"), "--no-bitstream", cwd=tmp_path)
    assert rc == 0, err
    dep = tmp_path / "dep"
    for f in ("run_policy.py", "pbdcae_board/fpga.py", "pbdcae_board/loop.py", "golden/lstm.py", "bundle.pbb",
              "host/lstm.npz", "host/policy.json", "deploy.json", "README.md"):
        assert (dep / f).is_file(), f
    assert not (dep / "overlay").exists() and any((dep / "csim").iterdir())
    assert json.loads((dep / "deploy.json").read_text())["beat_pixels"] == 1     # 23 x 21: one pixel a beat
    # a clean interpreter, the deploy folder only: torch must not be imported, nor pbdcae_gen
    probe = ("import runpy, sys; sys.argv = ['run_policy.py', '--backend', 'csim', '--data', %r, '--episode', '0', "
             "'--steps', '20']\ntry:\n    runpy.run_path('run_policy.py', run_name='__main__')\nfinally:\n"
             "    bad = [m for m in sys.modules if m == 'torch' or m.startswith('pbdcae_gen')]\n"
             "    print('IMPORTED', bad)\n") % str(lab / "demos.h5")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    p = subprocess.run([sys.executable, "-c", probe], cwd=dep, capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "IMPORTED []" in p.stdout
    steps = [ln for ln in p.stdout.splitlines() if ln.startswith("step ")]
    assert len(steps) == 20
    for stage in ("preprocess", "encoder", "lstm", "total", "fps"):
        assert any(ln.startswith(stage) for ln in p.stdout.splitlines()), stage
    # the same joints as the PC's policy on the same episode (csim backend, recorded joints fed back)
    import h5py
    with h5py.File(lab / "demos.h5") as f:
        g = f["episodes"][sorted(f["episodes"])[0]]
        frames, joints = g["frames"][:20], g["joints"][:20]
        grip = np.asarray(g["gripper"]).reshape(len(g["frames"]), -1)[:20, 0]
    pol = Policy.from_project(str(lab / "hls"), backend="golden")
    pol.reset()
    for t, line in enumerate(steps):
        want, wg = pol.step(frames[t], joints[t], float(grip[t]))
        got = np.array([float(v) for v in line.split("joints")[1].split("gripper")[0].split()])
        assert np.allclose(got, want, atol=0.006), t          # printed with 2 decimals
        assert abs(float(line.split("gripper")[1]) - wg) < 0.0006


def test_deploy_with_a_bitstream_checks_the_hwh(lab, tmp_path):
    import shutil
    project = tmp_path / "hls"
    shutil.copytree(lab / "hls", project)
    rc, _, err = run("deploy", str(project), "-o", "d1", cwd=tmp_path)
    assert_clean_error(rc, err, "bitstream/pbdcae.bit: missing")
    assert not (tmp_path / "d1").exists()
    _fake_bitstream(project, project_id="0x12345678")              # another project's bitstream
    rc, _, err = run("deploy", str(project), "-o", "d1", cwd=tmp_path)
    assert_clean_error(rc, err, "a bitstream from another project")
    _fake_bitstream(project)
    rc, out, err = run("deploy", str(project), "-o", "d1", cwd=tmp_path)
    assert rc == 0, err
    assert (tmp_path / "d1" / "overlay" / "pbdcae.bit").is_file() and (tmp_path / "d1" / "overlay" / "pbdcae.hwh").is_file()
    info = json.loads((tmp_path / "d1" / "deploy.json").read_text())
    assert info["bitstream"] is True and info["board"] == "zcu102" and info["csim_module"] is None
    rc, _, err = run("deploy", str(project), "-o", "d1", cwd=tmp_path)            # exists: --force needed
    assert_clean_error(rc, err, "already exists")
    assert run("deploy", str(project), "-o", "d1", "--force", cwd=tmp_path)[0] == 0
    # on a PC the fpga backend stops at pynq (or a missing device) with one line
    p = subprocess.run([sys.executable, "run_policy.py", "--data", str(lab / "demos.h5"), "--steps", "2"],
                       cwd=tmp_path / "d1", capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.startswith("run_policy: error:") and len(p.stderr.strip().splitlines()) == 1


def _no_arch_cell(project):
    man = json.loads((project / "project.json").read_text())
    (project / "bitstream" / "pbdcae.hwh").write_text(HWH.format(id="0x" + man["bundle_sha256"][:8].upper()))


def _arch(value):
    def edit(project):
        man = json.loads((project / "project.json").read_text())
        (project / "bitstream" / "pbdcae.hwh").write_text(
            HWH_ARCH.format(id="0x" + man["bundle_sha256"][:8].upper(), arch=value))
    return edit


def _bit(fn):
    def edit(project):
        f = project / "bitstream" / "pbdcae.bit"
        f.write_bytes(fn(f.read_bytes()))
    return edit


OVERLAY_DAMAGE = {
    "hwh without pbdcae_arch": (_no_arch_cell, ["pbdcae.hwh", "pbdcae_arch missing", "this project's arch id"]),
    "hwh with another pbdcae_arch": (_arch("0xDEADBEEF"), ["pbdcae.hwh", "pbdcae_arch 0xDEADBEEF"]),
    "empty bit": (_bit(lambda b: b""), ["pbdcae.bit", "empty"]),
    "truncated bit": (_bit(lambda b: b[:-7]), ["pbdcae.bit", "field e", "truncated"]),
    "truncated header": (_bit(lambda b: b[:30]), ["pbdcae.bit", "header field"]),
    "no preamble": (_bit(lambda b: b"\x00" * 64), ["pbdcae.bit", "no .bit preamble"]),
    "bit for another part": (lambda p: (p / "bitstream" / "pbdcae.bit").write_bytes(fake_bit("xczu3eg-sbva484-1-i")),
                             ["pbdcae.bit", "field b (part)", "xczu3eg", "xczu9eg"]),
}


@pytest.mark.parametrize("case", sorted(OVERLAY_DAMAGE))
def test_deploy_refuses_a_damaged_overlay(lab, tmp_path, case):
    """The project's own overlay, and the same files reused with --bitstream-from: refused in one
    line naming the file and field, nothing written."""
    edit, words = OVERLAY_DAMAGE[case]
    project = tmp_path / "hls"
    shutil.copytree(lab / "hls", project)
    _fake_bitstream(project)
    assert run("deploy", str(project), "-o", "good", cwd=tmp_path)[0] == 0
    edit(project)
    rc, _, err = run("deploy", str(project), "-o", "d1", cwd=tmp_path)
    assert_clean_error(rc, err, *words)
    assert not (tmp_path / "d1").exists()
    for name in ("pbdcae.bit", "pbdcae.hwh"):         # the same damage in a deploy folder reused later
        shutil.copyfile(project / "bitstream" / name, tmp_path / "good" / "overlay" / name)
    rc, _, err = run("deploy", str(project), "-o", "d2", "--bitstream-from", "good", cwd=tmp_path)
    assert_clean_error(rc, err, *[w.replace("this project's", "deploy.json's") for w in words])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good", "hls"]


@pytest.mark.parametrize("case,needle", [("noboard", "exported without --board"), ("dcae", "host/lstm.npz"),
                                         ("inside", "contains the input"), ("notproject", "not a generated HLS project")])
def test_deploy_bad_input(lab, tmp_path, case, needle):
    args = {"noboard": [str(lab / "hls-noboard"), "-o", "d"],
            "dcae": None, "inside": [str(lab / "hls"), "-o", str(lab)],
            "notproject": [str(lab / "run"), "-o", "d", "--no-bitstream"]}[case]
    if case == "dcae":
        assert main(["export", str(lab / "run"), "-o", str(tmp_path / "hd"), "--board", "zcu102", "--vectors", "1"]) == 0
        args = [str(tmp_path / "hd"), "-o", "d", "--no-bitstream"]
    rc, _, err = run("deploy", *args, cwd=tmp_path)
    assert_clean_error(rc, err, needle)
    assert not (tmp_path / "d").exists()


# the deploy folder's own loop (its copy of pbdcae_board, built as run_policy.py builds it), recording
# the input its encoder is given for each frame
RECORD_INPUTS = """
import sys
import numpy as np
import pbdcae_board
from golden import LstmRuntime, read_bundle
from pbdcae_board.encoders import make
from pbdcae_board.loop import BoardPolicy
assert pbdcae_board.__file__.startswith(sys.argv[1]), pbdcae_board.__file__
bundle = read_bundle("bundle.pbb")
golden, seen = make("golden", bundle), []
policy = BoardPolicy.for_bundle(bundle, LstmRuntime.load("host/lstm.npz"),
                                lambda x: (seen.append(np.array(x)), golden.integers(x))[1])
for f in np.load(sys.argv[2]):
    policy.step(f, np.zeros(policy.joints, np.float32), 0.0)
np.save(sys.argv[3], np.stack(seen))
"""


def test_odd_frames_reach_the_encoder_as_the_same_bytes_in_training_the_pc_and_the_deploy_folder(lab, tmp_path):
    """One preprocessing: frames of a size the model does not take (37x29 for its 23x21) become the
    same encoder input bytes in training's loader (batched), the importers' entry, the PC's Policy
    and the deploy folder's loop."""
    odd = tmp_path / "odd.h5"
    synthesize(str(odd), 3, seed=6, height=37, width=29, length=30, progress=False)
    with DemoFile(str(odd)) as d:
        raw = np.concatenate([d.frames(n) for n in d.names("train")])
    loader = FrameDataset(str(odd), "train", 23, 21)
    training = np.stack([t.numpy() for t in loader.__getitems__(list(range(len(loader))))])
    assert training.shape == (len(raw), 23, 21, 3)
    assert np.array_equal(training, np.stack([to_model_input(f, 23, 21) for f in raw]))

    policy = Policy.from_run(str(lab / "lstm"), backend="golden")
    encode, seen = policy.loop.encode, []
    policy.loop.encode = lambda x: (seen.append(np.array(x)), encode(x))[1]
    for f in raw:
        policy.step(f, np.zeros(12, np.float32), 0.0)
    assert np.array_equal(np.stack(seen), training)

    rc, _, err = run("deploy", str(lab / "hls"), "-o", str(tmp_path / "dep"), "--no-bitstream", cwd=tmp_path)
    assert rc == 0, err
    np.save(tmp_path / "frames.npy", raw)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    p = subprocess.run([sys.executable, "-c", RECORD_INPUTS, str(tmp_path / "dep"), str(tmp_path / "frames.npy"),
                        str(tmp_path / "board.npy")], cwd=tmp_path / "dep", capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert np.array_equal(np.load(tmp_path / "board.npy"), training)


def _run_policy(dep, *args):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, "run_policy.py", *args], cwd=dep, capture_output=True, text=True, env=env)


def test_board_cpu_encoder_backend_and_fallback(lab, tmp_path):
    """run_policy.py --backend cpu (the CPU encoder through its C ABI, compiled in the deploy folder
    on first use; NEON on the board, this PC's fastest path here) gives the joints of --backend
    golden; --fallback cpu takes it when no overlay loads (no pynq on a PC)."""
    rc, out, err = run("deploy", str(lab / "hls"), "-o", str(tmp_path / "dep"), "--no-bitstream", cwd=tmp_path)
    assert rc == 0, err
    dep = tmp_path / "dep"
    assert all((dep / "cpu" / f).is_file() for f in ("cpu_encoder_capi.cpp", "cpu_encoder.h", "layers.pbce"))
    data = ["--data", str(lab / "demos.h5"), "--episode", "1", "--steps", "12"]
    steps = {}
    for name, args in (("golden", ("--backend", "golden")), ("cpu", ("--backend", "cpu", "--threads", "2")),
                       ("portable", ("--backend", "cpu", "--isa", "portable")),
                       ("fallback", ("--backend", "fpga", "--fallback", "cpu"))):
        p = _run_policy(dep, *args, *data)
        assert p.returncode == 0, p.stderr
        steps[name] = [ln for ln in p.stdout.splitlines() if ln.startswith("step ")]
        if name != "golden":
            want = "path portable" if name == "portable" else f"path {available_paths()[0]}"
            assert want in p.stdout, p.stdout
    assert len(steps["golden"]) == 12
    assert steps["cpu"] == steps["golden"] == steps["portable"] == steps["fallback"]
    assert "falling back to the CPU encoder" in _run_policy(dep, "--fallback", "cpu", *data).stdout
    lacking = "neon" if "neon" not in available_paths() else "avx2"
    for args, needle in ((("--backend", "fpga"), "--fallback cpu"),
                         (("--backend", "cpu", "--isa", lacking), f"isa {lacking}: this CPU"),
                         (("--backend", "cpu", "--threads", "0"), "--threads")):
        p = _run_policy(dep, *args, *data)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("run_policy: error:"), p.stderr
        assert needle in lines[0], lines[0]


def test_dry_run_of_a_project_that_loads_and_streams_its_weights(lab, tmp_path):
    """Issue 27: a kv260 project with conv2 in UltraRAM and fc1 streamed from DDR deploys; the
    deployed C-sim gets the parameter image the board's driver builds from bundle.pbb (deploy.json
    "params"), and its joints are the golden backend's, step for step."""
    proj = tmp_path / "hls-kv260"
    assert main(["export", str(lab / "lstm"), "-o", str(proj), "--board", "kv260", "--vectors", "1",
                 "--storage", "conv2=uram", "--storage", "fc1=ddr"]) == 0
    man = json.loads((proj / "project.json").read_text())
    assert man["storage"]["conv2"] == "uram" and man["storage"]["fc1"] == "ddr"
    # the weights of conv2 and fc1, then their thresholds (they live where the weights do)
    assert [(e["layer"], e.get("kind", "weights")) for e in man["params"]] == [
        ("conv2", "weights"), ("fc1", "weights"), ("conv2", "thresholds"), ("fc1", "thresholds")]
    assert man["params"][0]["offset"] == 0
    rc, out, err = run("deploy", str(proj), "-o", str(tmp_path / "dep"), "--no-bitstream", cwd=tmp_path)
    assert rc == 0, err
    dep = tmp_path / "dep"
    info = json.loads((dep / "deploy.json").read_text())
    assert info["params"] == man["params"] and info["arch_id"] == man["arch_id"]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    steps = {}
    for backend in ("csim", "golden"):
        p = subprocess.run([sys.executable, "run_policy.py", "--backend", backend, "--data", str(lab / "demos.h5"),
                            "--episode", "0", "--steps", "6"], cwd=dep, capture_output=True, text=True, env=env)
        assert p.returncode == 0, p.stdout + p.stderr
        steps[backend] = [ln for ln in p.stdout.splitlines() if ln.startswith("step ")]
    assert len(steps["csim"]) == 6 and steps["csim"] == steps["golden"]


@pytest.fixture(scope="module")
def retrained(lab):
    """Issue 27: the lab's policy exported with --weights runtime (A), and a retrained one: another
    DCAE seed and its own LSTM, the same preset, exported the same way (B, the planner's same
    folding) and with another folding (C)."""
    data = str(lab / "demos.h5")
    assert main(["train", "dcae", "--data", data, "-o", str(lab / "run2"), "--preset", "tiny", "--seed", "5",
                 "--epochs", "1", "--batch-size", "4", "--val-frames", "4", "--device", "cpu", "--quiet"]) == 0
    assert main(["train", "lstm", "--encoder", str(lab / "run2"), "--data", data, "-o", str(lab / "lstm2"),
                 "--epochs", "2", "--batch-size", "2", "--device", "cpu", "--quiet"]) == 0
    for name, run_dir, extra in (("rt-a", "lstm", []), ("rt-b", "lstm2", []), ("rt-c", "lstm2", ["--fold", "fc1=1x7"])):
        assert main(["export", str(lab / run_dir), "-o", str(lab / name), "--board", "zcu102", "--vectors", "1",
                     "--weights", "runtime", *extra]) == 0
    return lab / "rt-a", lab / "rt-b", lab / "rt-c"


def test_a_retrained_bundle_deploys_onto_an_existing_overlay(retrained, tmp_path):
    """deploy B --bitstream-from A: B's bundle, host files and parameter layout, A's fabric (here the
    dry run's C-sim module); the deployed loop's joints are B's golden backend's, step for step."""
    a, b, c = retrained
    man_a, man_b = (json.loads((p / "project.json").read_text()) for p in (a, b))
    assert man_a["weights"] == man_b["weights"] == "runtime" and man_a["bundle_sha256"] != man_b["bundle_sha256"]
    assert man_a["arch_id"] == man_b["arch_id"] and man_a["params"] == man_b["params"]
    assert any(e.get("kind") == "thresholds" for e in man_b["params"])
    rc, out, err = run("deploy", str(a), "-o", str(tmp_path / "dep-a"), "--no-bitstream", cwd=tmp_path)
    assert rc == 0, err
    rc, out, err = run("deploy", str(b), "-o", str(tmp_path / "dep-b"), "--bitstream-from", str(tmp_path / "dep-a"),
                       cwd=tmp_path)
    assert rc == 0, err
    dep = tmp_path / "dep-b"
    info = json.loads((dep / "deploy.json").read_text())
    assert info["bitstream"] is False and info["overlay_from"]["folder"] == "dep-a"
    assert info["bundle_sha256"] == man_b["bundle_sha256"] and info["params"] == man_b["params"]
    mod_a = next((tmp_path / "dep-a" / "csim").iterdir())
    assert (dep / info["files"]["csim"]).read_bytes() == mod_a.read_bytes()          # A's fabric, not B's
    assert (dep / "bundle.pbb").read_bytes() == (b / "bundle.pbb").read_bytes()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    steps = {}
    for backend in ("csim", "golden"):
        p = subprocess.run([sys.executable, "run_policy.py", "--backend", backend, "--data", str(retrained[0].parent /
                            "demos.h5"), "--episode", "0", "--steps", "6"], cwd=dep, capture_output=True, text=True,
                           env=env)
        assert p.returncode == 0, p.stdout + p.stderr
        steps[backend] = [ln for ln in p.stdout.splitlines() if ln.startswith("step ")]
    assert len(steps["csim"]) == 6 and steps["csim"] == steps["golden"]


def test_the_load_protocol_puts_a_retrained_bundle_onto_a_bitstream(retrained, tmp_path):
    """With a (fake) bitstream: B's folder gets A's bit and hwh; the driver, against the fake overlay
    whose fabric is A's C-sim, writes the Vitis HLS registers (literals here) and loads B's image
    built from B's deploy folder; the integers are B's golden ones."""
    a, b, _ = retrained
    man_a = json.loads((a / "project.json").read_text())
    _fake_bitstream(a)
    (a / "bitstream" / "pbdcae.hwh").write_text(HWH_ARCH.format(id="0x" + man_a["bundle_sha256"][:8].upper(),
                                                               arch=man_a["arch_id"]))
    try:
        assert run("deploy", str(a), "-o", str(tmp_path / "dep-a"), cwd=tmp_path)[0] == 0
        rc, out, err = run("deploy", str(b), "-o", str(tmp_path / "dep-b"), "--bitstream-from",
                           str(tmp_path / "dep-a"), cwd=tmp_path)
        assert rc == 0, err
    finally:
        shutil.rmtree(a / "bitstream")
    swapped = tmp_path / "dep-swapped"                 # an overlay replaced behind deploy.json's back
    shutil.copytree(tmp_path / "dep-a", swapped)
    (swapped / "overlay" / "pbdcae.hwh").write_text(HWH_ARCH.format(id="0x0", arch="0x0BADBEEF"))
    rc, out, err = run("deploy", str(b), "-o", str(tmp_path / "dep-x"), "--bitstream-from", str(swapped), cwd=tmp_path)
    assert_clean_error(rc, err, "pbdcae_arch 0x0BADBEEF", man_a["arch_id"])
    (swapped / "overlay" / "pbdcae.hwh").write_text("<EDKSYSTEM")
    assert_clean_error(*run("deploy", str(b), "-o", str(tmp_path / "dep-x"), "--bitstream-from", str(swapped),
                            cwd=tmp_path)[::2], "not a readable hardware handoff")
    assert not (tmp_path / "dep-x").exists()
    dep = tmp_path / "dep-b"
    info = json.loads((dep / "deploy.json").read_text())
    assert info["bitstream"] is True and info["overlay_from"]["project_id"] != info["project_id"]
    assert (dep / "overlay" / "pbdcae.hwh").read_bytes() == (tmp_path / "dep-a" / "overlay" / "pbdcae.hwh").read_bytes()
    bundle_b = read_bundle(str(dep / "bundle.pbb"))
    image = params.image(bundle_b, info["params"])                 # what run_policy's fpga backend builds
    sim = csim.CSim(a)                                             # the fabric of A's bitstream
    h, w, _ = bundle_b.input_shape
    ol = fake_pynq.FakeOverlay(sim.run_top, h, w, load=sim.set_params, param_words=image.size)
    with pytest.raises(FpgaError, match=r"pbdcae.hwh: pbdcae_arch 0x.*, but deploy.json's arch id is 0x12345678"):
        FpgaEncoder(str(dep / "overlay" / "pbdcae.bit"), h, w, bundle_b.feature_size, arch_id="0x12345678",
                    overlay=fake_pynq.FakeOverlay(sim.run_top, h, w), allocate=fake_pynq.allocate)
    enc = FpgaEncoder(str(dep / "overlay" / "pbdcae.bit"), h, w, bundle_b.feature_size, overlay=ol,
                      allocate=fake_pynq.allocate, timeout_s=0.5, param_image=image, arch_id=info["arch_id"])
    addr = enc.params.physical_address
    assert ol.encoder.log == [(0x10, addr & 0xFFFFFFFF), (0x14, addr >> 32), (0x1c, 1), (0x00, 0x01),
                              (0x1c, 0), (0x00, 0x10), (0x00, 0x81)]
    rng = np.random.default_rng(3)
    final = bundle_b.layers[-1].name
    for _ in range(3):
        f = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        assert np.array_equal(enc.integers(f), run_encoder(bundle_b, f)[final].reshape(-1))
    assert ol.loads == 1
    enc.close()


def test_another_folding_is_refused_in_one_line(retrained, tmp_path):
    a, _, c = retrained
    man_a, man_c = (json.loads((p / "project.json").read_text()) for p in (a, c))
    assert man_a["arch_id"] != man_c["arch_id"]
    assert run("deploy", str(a), "-o", str(tmp_path / "dep-a"), "--no-bitstream", cwd=tmp_path)[0] == 0
    rc, out, err = run("deploy", str(c), "-o", str(tmp_path / "dep-c"), "--bitstream-from", str(tmp_path / "dep-a"),
                       cwd=tmp_path)
    assert_clean_error(rc, err, str(c), str(tmp_path / "dep-a"), man_a["arch_id"], man_c["arch_id"])
    assert not (tmp_path / "dep-c").exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    broken = tmp_path / "dep-broken"
    shutil.copytree(tmp_path / "dep-a", broken)
    info = json.loads((broken / "deploy.json").read_text())
    (broken / "deploy.json").write_text(json.dumps({**info, "clock_mhz": "fast"}))
    for args, needle in (((str(tmp_path / "nowhere"),), "not a deploy folder"),
                         ((str(broken),), "field 'clock_mhz' is 'fast'"),
                         ((str(tmp_path / "dep-a"), "--no-bitstream"), "drop --no-bitstream")):
        rc, out, err = run("deploy", str(c), "-o", str(tmp_path / "dep-c"), "--bitstream-from", *args, cwd=tmp_path)
        assert_clean_error(rc, err, needle)
        assert not (tmp_path / "dep-c").exists()
