"""`pbdcae-gen deploy PROJECT -o FOLDER`: one folder to copy to the board.

    FOLDER/run_policy.py        the loop (pbdcae_board/run_policy.py)
    FOLDER/pbdcae_board/        the board runtime (pbdcae_board/), numpy only
    FOLDER/golden/              the numpy golden package (bundle reader, host affine, LSTM)
    FOLDER/bundle.pbb           the encoder bundle (host affine; the golden backend)
    FOLDER/host/                lstm.npz, policy.json of the exported LSTM run
    FOLDER/overlay/             pbdcae.bit, pbdcae.hwh (from PROJECT/bitstream/, checked against the project;
                                with --bitstream-from OTHER: OTHER's, when its arch id is PROJECT's)
    FOLDER/csim/                with --no-bitstream: the project's C-sim module for a PC dry run
                                (with --bitstream-from a dry-run OTHER: OTHER's module, the same fabric)
    FOLDER/cpu/                 the CPU encoder (C ABI source, layer description): --backend cpu, no overlay
    FOLDER/deploy.json          what was deployed (docs/format.md)
    FOLDER/README.md            the board's set-up steps

Written into a temporary folder beside FOLDER and renamed: nothing half-written."""
from __future__ import annotations

import json
import shutil
import sysconfig
from pathlib import Path

import golden
import pbdcae_board
from golden import read_bundle

from .. import __version__
from ..artefacts import open_project
from ..common.atomic import read_json, staged_dir
from ..common.errors import PbdcaeError
from ..common.native import hw_dir
from ..common.outputs import check_output
from ..hls import csim
from ..hls.project import project_id
from .cpu_encoder import layer_specs, write_specs
from .overlay_files import check_bitstream, check_hwh, same_id

PYNQ_IMAGE = "PYNQ 3.0.1 (Python 3.10, numpy) or newer on a ZCU102/ZCU104/Ultra96-V2/KV260/PYNQ-Z2 image"


def read_deploy_manifest(folder: str | Path) -> dict:
    """deploy.json of a deploy folder, checked for what --bitstream-from reads of it."""
    path = Path(folder) / "deploy.json"
    if not path.is_file():
        raise PbdcaeError(f"{folder}: not a deploy folder (no deploy.json)")
    info = read_json(path)
    if not isinstance(info, dict) or info.get("format") != "pbdcae-deploy":
        raise PbdcaeError(f"{path}: not a pbdcae-deploy manifest")
    if not isinstance(info.get("bitstream"), bool) or not isinstance(info.get("files"), dict):
        raise PbdcaeError(f"{path}: field 'bitstream' or 'files' missing (deploy it again)")
    clock = info.get("clock_mhz")
    if isinstance(clock, bool) or not isinstance(clock, (int, float)) or not 0 < clock < 2000:
        raise PbdcaeError(f"{path}: field 'clock_mhz' is {clock!r}, expected the overlay's clock in MHz")
    return info


def overlay_source(project: str, man: dict, other: str) -> tuple[dict, dict[str, Path]]:
    """(OTHER's deploy.json, {role: file}) of the fabric a project deploys onto with --bitstream-from:
    OTHER's overlay (bitstream + hwh) or, for a dry-run OTHER, its C-sim module; refused in one
    line naming both folders and both arch ids unless they are equal (the same architecture,
    folding, storage and ROM constants: the new bundle's weights and thresholds load at start)."""
    info = read_deploy_manifest(other)
    mine, theirs = man.get("arch_id"), info.get("arch_id")
    if not same_id(mine, theirs):
        raise PbdcaeError(f"{project}: arch id {mine or 'missing'}, but the overlay of {other} is arch id "
                          f"{theirs or 'missing'} (another architecture, folding, storage or ROM constants): "
                          f"export with its folding and `weights` runtime, or build a bitstream of its own")
    roles = ("bitstream", "hwh") if info["bitstream"] else ("csim",)
    files = {}
    for role in roles:
        rel = info["files"].get(role)
        f = Path(other) / rel if isinstance(rel, str) else None
        if f is None or not f.is_file():
            raise PbdcaeError(f"{other}: its {role} file {rel or '(none listed)'} is missing (deploy it again)")
        files[role] = f
    if info["bitstream"]:       # the files as they are now, not as deploy.json remembers them
        check_bitstream(files["bitstream"], man.get("part"))
        check_hwh(files["hwh"], project_id=None, arch_id=theirs, whose=f"{other}/deploy.json's")
    return info, files


def _copy_cpu_encoder(bundle_path: Path, dest: Path) -> None:
    """cpu/: the CPU encoder's C ABI source and the encoder's layer description, for
    `run_policy.py --backend cpu` (pbdcae_board/cpu.py compiles it on the board at first use)."""
    dest.mkdir()
    for f in ("cpu_encoder_capi.cpp", "cpu_encoder.h"):
        shutil.copyfile(hw_dir() / "cpu" / f, dest / f)
    (dest / "layers.pbce").write_bytes(write_specs(layer_specs(read_bundle(str(bundle_path)))))


def deploy(project: str, out: str, no_bitstream: bool = False, force: bool = False,
           bitstream_from: str | None = None) -> Path:
    """bitstream_from: another deploy folder whose overlay (or, dry run, C-sim module) the new
    folder reuses when its arch id is the project's (overlay_source); PROJECT needs no bitstream."""
    man = open_project(project)
    proj = Path(project)
    check_output(out, [project] + ([bitstream_from] if bitstream_from else []))
    dest = Path(out)
    if dest.exists() and not force:
        raise PbdcaeError(f"{dest}: already exists (use `force` to replace it)")
    if dest.exists() and not dest.is_dir():
        raise PbdcaeError(f"{dest}: exists and is not a folder")
    if man.get("board_flow") is not True:
        raise PbdcaeError(f"{project}: exported without `board`, so it has no block design or bitstream; "
                          f"re-export with `board` {man.get('board', 'zcu102')}")
    host = proj / "host"
    if not (host / "lstm.npz").is_file() or not (host / "policy.json").is_file():
        raise PbdcaeError(f"{project}: host/lstm.npz or host/policy.json missing (export the LSTM run, "
                          f"not the DCAE, to get the policy files)")
    bit, hwh = proj / "bitstream" / "pbdcae.bit", proj / "bitstream" / "pbdcae.hwh"
    want_id = project_id(man["bundle_sha256"]) if isinstance(man.get("bundle_sha256"), str) else None
    other, other_files = overlay_source(project, man, bitstream_from) if bitstream_from else (None, None)
    if other is None and not no_bitstream:
        for f in (bit, hwh):
            if not f.is_file():
                raise PbdcaeError(f"{f}: missing (run make ip && make bitstream in {project} on the lab machine, "
                                  f"or deploy with `no_bitstream` for a dry run with the C-sim)")
        check_bitstream(bit, man.get("part"))
        check_hwh(hwh, project_id=want_id or "missing", arch_id=man.get("arch_id"), whose="this project's")
    clock = pl_clock(proj, man, not no_bitstream)
    if other is not None:                # the overlay's clock is the one the fabric runs at
        clock = {"clock_mhz": other["clock_mhz"], "clock_mhz_planned": man.get("clock_mhz"),
                 "clock_source": f"overlay of {Path(bitstream_from).name} ({other.get('clock_source', 'plan')})"}
        no_bitstream = not other["bitstream"]
    with staged_dir(str(dest), replace=force, what="deploy folder") as staged:
        tmp = Path(staged)
        board_src = Path(pbdcae_board.__file__).parent
        shutil.copytree(board_src, tmp / "pbdcae_board", ignore=shutil.ignore_patterns("__pycache__", "run_policy.py"))
        shutil.copyfile(board_src / "run_policy.py", tmp / "run_policy.py")
        shutil.copytree(Path(golden.__file__).parent, tmp / "golden", ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copyfile(proj / "bundle.pbb", tmp / "bundle.pbb")
        (tmp / "host").mkdir()
        for f in ("lstm.npz", "policy.json"):
            shutil.copyfile(host / f, tmp / "host" / f)
        files = {"bundle": "bundle.pbb", "lstm": "host/lstm.npz"}
        _copy_cpu_encoder(proj / "bundle.pbb", tmp / "cpu")
        files["cpu"] = "cpu/layers.pbce"
        csim_module = None
        if other is not None and no_bitstream:          # the dry-run overlay: OTHER's C-sim module
            (tmp / "csim").mkdir()
            shutil.copyfile(other_files["csim"], tmp / "csim" / other_files["csim"].name)
            csim_module = other.get("csim_module") or "pbdcae_csim"
            files["csim"] = f"csim/{other_files['csim'].name}"
        elif other is not None:
            (tmp / "overlay").mkdir()
            shutil.copyfile(other_files["bitstream"], tmp / "overlay" / "pbdcae.bit")
            shutil.copyfile(other_files["hwh"], tmp / "overlay" / "pbdcae.hwh")
            files.update(bitstream="overlay/pbdcae.bit", hwh="overlay/pbdcae.hwh")
        elif no_bitstream:
            b = csim.build(proj)
            (tmp / "csim").mkdir()
            ext = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
            shutil.copyfile(b.module_path, tmp / "csim" / f"pbdcae_csim{ext}")
            csim_module = "pbdcae_csim"
            files["csim"] = f"csim/pbdcae_csim{ext}"
        else:
            (tmp / "overlay").mkdir()
            shutil.copyfile(bit, tmp / "overlay" / "pbdcae.bit")
            shutil.copyfile(hwh, tmp / "overlay" / "pbdcae.hwh")
            files.update(bitstream="overlay/pbdcae.bit", hwh="overlay/pbdcae.hwh")
        info = {"format": "pbdcae-deploy", "version": 1, "generator": __version__, "project": proj.name,
                "board": man.get("board"), "part": man.get("part"), **clock,
                "project_id": want_id, "bundle_sha256": man.get("bundle_sha256"),
                "arch_id": man.get("arch_id"), "storage": man.get("storage", {}),
                # the parameter image's layout: the driver builds the image from bundle.pbb and loads it
                "params": man.get("params") or [],
                "input_shape": man["input_shape"], "features": man["features"],
                # pixels per MM2S beat: the driver packs frames for it and checks the .hwh's DMA
                "beat_pixels": man.get("beat_pixels", 1),
                "bitstream": not no_bitstream, "csim_module": csim_module, "files": files,
                # whose overlay this is: its pbdcae_id is that project's, not this bundle's
                "overlay_from": None if other is None else {
                    "folder": Path(bitstream_from).name, "project": other.get("project"),
                    "project_id": other.get("project_id"), "arch_id": other.get("arch_id")}}
        (tmp / "deploy.json").write_text(json.dumps(info, indent=1) + "\n")
        (tmp / "README.md").write_text(_readme(info))
    return dest


def pl_clock(proj: Path, man: dict, bitstream: bool) -> dict:
    """clock_mhz as the board runs it: the PL clock the block design got, which vivado/build_bd.tcl
    reads back from the PS (an integer divisor of its PLL: 187.5 MHz for a 200 MHz request on a
    ZCU102's IOPLL) into bitstream/pl_clock.txt; the plan's clock where there is no bitstream.
    Also clock_mhz_planned and clock_source."""
    planned = man.get("clock_mhz")
    f = proj / "bitstream" / "pl_clock.txt"
    if not bitstream or not f.is_file():
        return {"clock_mhz": planned, "clock_mhz_planned": planned, "clock_source": "plan"}
    words = f.read_text(errors="replace").split()
    try:
        if len(words) != 2 or words[0] != "pl_clock_mhz":
            raise ValueError
        mhz = float(words[1])
        if not 0 < mhz < 2000:
            raise ValueError
    except ValueError:
        raise PbdcaeError(f"{f}: expected 'pl_clock_mhz MHZ' (written by vivado/build_bd.tcl), got "
                          f"{' '.join(words)[:60]!r}") from None
    return {"clock_mhz": mhz, "clock_mhz_planned": planned, "clock_source": "block design (bitstream/pl_clock.txt)"}


def _readme(info: dict) -> str:
    h, w, _ = info["input_shape"]
    reused = "" if not info.get("overlay_from") else (
        f"\nThe overlay is {info['overlay_from']['folder']}'s (project {info['overlay_from']['project']}, arch id "
        f"{info['arch_id']}): this bundle's weights and thresholds load into it at start.\n")
    dry = reused + ("" if info["bitstream"] else (
        "\nThis folder was made with `--no-bitstream`: it has no overlay, only the C-sim module of the\n"
        "project (for this PC's Python). Run it here with `--backend csim` or `--backend golden`.\n"))
    return f"""# PB-DCAE policy for {info['board']} ({info['project']})

Generated by pbdcae-gen {info['generator']}. Encoder input {h}x{w} RGB, {info['features']} features,
clock {info['clock_mhz']:g} MHz ({info['clock_source']}; planned at {info['clock_mhz_planned']:g} MHz), project id {info['project_id']}.
{dry}
## On the board

1. Flash the SD card with {PYNQ_IMAGE}; boot, and find the board on the network.
2. Copy this folder: `scp -r {Path(info['project']).name}-deploy xilinx@<board>:~/pbdcae` (any name).
3. On the board, as the user that runs PYNQ (its Python has pynq and numpy):

```
cd ~/pbdcae
sudo -E python3 run_policy.py --camera 0 --steps 500            # camera -> FPGA encoder -> LSTM -> joints
sudo -E python3 run_policy.py --data demos.h5 --episode 0 --steps 100   # a recorded episode (needs h5py)
```

`run_policy.py` prints each step's joint command (degrees, the order of host/policy.json) and
gripper command, then the time per stage (preprocess, encoder, LSTM, total, fps) as the paper's
Table II. `--backend golden` runs the encoder in numpy instead of the fabric (bit-identical, slow);
`--backend cpu` the bit-packed CPU encoder on the ARM (NEON; compiled with the board's g++ on first
use), and `--fallback cpu` takes it when no overlay loads (bit-identical; 24-49 ms per paper
frame on the 1.2 GHz Cortex-A53, an estimate from instruction counts: docs/architecture.md).
Errors (missing bitstream, an .hwh without the encoder, a DMA time-out) are one line.
"""
