"""The board flow as far as a PC allows: the generated Vivado Tcl run by a real Tcl interpreter
(Python's own, tkinter.Tcl) with Vivado's commands replaced by recording stand-ins, and the
exported Makefile's tool checks.  This proves the script's structure (cells, connections, DMA
length width, address map, clock, outputs, the timing check), not that Vivado accepts it."""
from __future__ import annotations

import os
import shutil
import subprocess
import tkinter


from pbdcae_gen.hls.plan import make_plan
from pbdcae_gen.hls.project import write_project
from pbdcae_gen.vision.export import model_to_bundle

from conftest import get_model


STUBS = r"""
set rec {}
proc record {args} { global rec; lappend rec $args }
foreach cmd {create_project set_property update_ip_catalog create_bd_design apply_bd_automation
             connect_bd_intf_net connect_bd_net assign_bd_address validate_bd_design save_bd_design
             add_files launch_runs wait_on_run open_run} {
    proc $cmd {args} [string map [list CMD $cmd] {record CMD {*}$args; return {}}]
}
proc current_project {args} { return proj }
proc current_fileset {args} { return sources_1 }
proc get_board_parts {args} { record get_board_parts {*}$args; return [list "[string trimright [lindex $args end] *]3.4"] }
proc create_bd_cell {args} { record create_bd_cell {*}$args; return "/[lindex $args end]" }
proc get_bd_intf_pins {p} { return "/$p" }
proc get_bd_pins {p} { return "/$p" }
proc get_bd_addr_segs {p} { return "/$p" }
proc get_files {f} { return "$::bd_dir/$f" }
proc get_runs {r} { return $r }
proc get_timing_paths {args} { if {"-hold" in $args} { return worst_hold }; return worst_setup }
proc make_wrapper {args} { record make_wrapper {*}$args; return "$::proj_dir/x.gen/sources_1/bd/pbdcae/hdl/pbdcae_wrapper.v" }
proc get_property {name obj} {
    switch -- $name {
        PROGRESS { return "100%" }
        DIRECTORY { if {$obj eq "proj"} { return $::proj_dir }; return $::impl_dir }
        SLACK { if {$obj eq "worst_hold"} { return $::fake_whs }; return $::fake_wns }
        CONFIG.PSU__CRL_APB__PL0_REF_CTRL__ACT_FREQMHZ { return 187.500000 }
        CONFIG.PCW_ACT_FPGA0_PERIPHERAL_FREQMHZ { return 100.000000 }
    }
    return {}
}
proc report_timing_summary {args} {
    record report_timing_summary {*}$args
    set fd [open [lindex $args end] w]; puts $fd "timing summary (stub)"; close $fd
}
catch {rename exit {}}
proc exit {{code 0}} { error "pbdcae-exit $code" }
"""


def _project(tmp_path, cfg="tiny", board="zcu102", clock=200.0, board_flow=True, storage=None):
    plan = make_plan(model_to_bundle(get_model(cfg)), clock_mhz=clock, board=board, storage=storage)
    out = tmp_path / f"hls-{board}"
    write_project(plan, str(out), "test", board_flow=board_flow)
    return out


def run_vivado_tcl(project, tmp_path, wns=0.25, whs=0.02, argv="", hwh=True):
    """Source vivado/build_bd.tcl with the stand-ins; returns (exit code, recorded calls)."""
    impl, proj = tmp_path / "impl", tmp_path / "vproj"
    handoff = proj / "pbdcae_bd.gen" / "sources_1" / "bd" / "pbdcae" / "hw_handoff"
    handoff.mkdir(parents=True, exist_ok=True)
    impl.mkdir(exist_ok=True)
    (impl / "pbdcae_wrapper.bit").write_bytes(b"BIT")
    if hwh:
        (handoff / "pbdcae.hwh").write_text("<hwh/>")
    tcl = tkinter.Tcl()
    tcl.eval(STUBS)
    tcl.eval(f"set impl_dir {{{impl}}}; set proj_dir {{{proj}}}; set bd_dir {{{proj}/pbdcae_bd.srcs/sources_1/bd/pbdcae}}; "
             f"set fake_wns {wns}; set fake_whs {whs}; set argv {{{argv}}}")
    msg = tcl.eval(f"catch {{source {{{project / 'vivado' / 'build_bd.tcl'}}}}} m; set m")
    assert msg.startswith("pbdcae-exit "), msg
    calls = [list(tcl.splitlist(c)) for c in tcl.splitlist(tcl.eval("set rec"))]
    return int(msg.split()[1]), calls


def _cells(calls):
    return {c[-1]: c[c.index("-vlnv") + 1] for c in calls if c[0] == "create_bd_cell"}


def _props(calls, target):
    out = {}
    for c in calls:
        if c[0] == "set_property" and c[1] == "-dict" and c[-1] == target:
            items = tkinter.Tcl().splitlist(c[2])
            out.update(dict(zip(items[::2], items[1::2])))
    return out


def test_zcu102_block_design_structure(tmp_path):
    project = _project(tmp_path)
    code, calls = run_vivado_tcl(project, tmp_path)
    assert code == 0
    assert _cells(calls) == {"ps": "xilinx.com:ip:zynq_ultra_ps_e", "encoder": "xilinx.com:hls:pbdcae_encoder",
                             "dma": "xilinx.com:ip:axi_dma", "pbdcae_id": "xilinx.com:ip:xlconstant",
                             "pbdcae_arch": "xilinx.com:ip:xlconstant"}
    import json
    man = json.loads((project / "project.json").read_text())
    sha = man["bundle_sha256"]
    assert _props(calls, "/pbdcae_id")["CONFIG.CONST_VAL"] == "0x" + sha[:8].upper()
    assert _props(calls, "/pbdcae_arch")["CONFIG.CONST_VAL"] == man["arch_id"]
    # all weights in ROM: no parameter reader, no second HP port
    assert "CONFIG.PSU__USE__S_AXI_GP3" not in _props(calls, "/ps")
    assert not any(c[-1] == "/encoder/m_axi_gmem" for c in calls)
    assert ["create_project", "-force", "pbdcae_bd", str(project / "vivado_project"), "-part",
            "xczu9eg-ffvb1156-2-e"] in calls
    assert ["set_property", "board_part", "xilinx.com:zcu102:part0:3.4", "proj"] in calls
    ps = _props(calls, "/ps")
    assert ps["CONFIG.PSU__CRL_APB__PL0_REF_CTRL__FREQMHZ"] == "200"
    assert ps["CONFIG.PSU__USE__S_AXI_GP2"] == "1" and ps["CONFIG.PSU__USE__M_AXI_GP0"] == "1"
    dma = _props(calls, "/dma")
    assert dma["CONFIG.c_include_sg"] == "0"                   # simple mode
    assert int(dma["CONFIG.c_sg_length_width"]) >= (4 * 23 * 21).bit_length()   # one tiny frame's bytes
    assert dma["CONFIG.c_sg_length_width"] == "26"
    assert ["connect_bd_intf_net", "/dma/M_AXIS_MM2S", "/encoder/pixels_in"] in calls
    assert ["connect_bd_intf_net", "/encoder/features_out", "/dma/S_AXIS_S2MM"] in calls
    autos = {(c[-1], c[2]): tkinter.Tcl().splitlist(c[4]) for c in calls if c[0] == "apply_bd_automation"}
    assert autos[("/encoder/s_axi_control", "xilinx.com:bd_rule:axi4")][:2] == ("Master", "/ps/M_AXI_HPM0_FPD")
    assert autos[("/dma/S_AXI_LITE", "xilinx.com:bd_rule:axi4")][:2] == ("Master", "/ps/M_AXI_HPM0_FPD")
    for m in ("/dma/M_AXI_MM2S", "/dma/M_AXI_S2MM"):
        assert autos[(m, "xilinx.com:bd_rule:axi4")][:2] == ("Slave", "/ps/S_AXI_HP0_FPD")
    assert ["add_files", "-norecurse", f"{tmp_path}/vproj/x.gen/sources_1/bd/pbdcae/hdl/pbdcae_wrapper.v"] in calls
    names = [c[0] for c in calls]
    last_auto = max(i for i, n in enumerate(names) if n == "apply_bd_automation")
    assert last_auto < names.index("assign_bd_address") < names.index("validate_bd_design") \
        < names.index("make_wrapper") < names.index("launch_runs")
    assert ["launch_runs", "impl_1", "-to_step", "write_bitstream", "-jobs", "4"] in calls
    assert (project / "bitstream" / "pbdcae.bit").read_bytes() == b"BIT"
    assert (project / "bitstream" / "pbdcae.hwh").is_file()
    # the PS's actual PL clock, read back (200 requested, 187.5 given), is what timing and deploy use
    assert "WNS 0.25 ns, WHS 0.02 ns at 187.500000 MHz (requested 200)" in (project / "bitstream" / "timing.txt").read_text()
    assert (project / "bitstream" / "pl_clock.txt").read_text().split() == ["pl_clock_mhz", "187.500000"]


def test_pynq_z2_uses_the_zynq7_ps_and_its_ports(tmp_path):
    project = _project(tmp_path, board="pynq-z2", clock=100.0)
    code, calls = run_vivado_tcl(project, tmp_path, argv="jobs=2")
    assert code == 0
    assert _cells(calls)["ps"] == "xilinx.com:ip:processing_system7"
    ps = _props(calls, "/ps")
    assert ps["CONFIG.PCW_FPGA0_PERIPHERAL_FREQMHZ"] == "100" and ps["CONFIG.PCW_USE_S_AXI_HP0"] == "1"
    autos = {c[-1]: tkinter.Tcl().splitlist(c[4]) for c in calls if c[0] == "apply_bd_automation" and c[2].endswith("axi4")}
    assert autos["/encoder/s_axi_control"][:2] == ("Master", "/ps/M_AXI_GP0")
    assert autos["/dma/M_AXI_MM2S"][:2] == ("Slave", "/ps/S_AXI_HP0")
    assert ["launch_runs", "impl_1", "-to_step", "write_bitstream", "-jobs", "2"] in calls
    assert ["set_property", "board_part", "tul.com.tw:pynq-z2:part0:3.4", "proj"] in calls


def test_the_parameter_reader_gets_a_second_hp_port_on_both_families(tmp_path):
    for board, clock, port, use, width in (
            ("kv260", 200.0, "/ps/S_AXI_HP1_FPD", "CONFIG.PSU__USE__S_AXI_GP3", "CONFIG.PSU__SAXIGP3__DATA_WIDTH"),
            ("pynq-z2", 100.0, "/ps/S_AXI_HP1", "CONFIG.PCW_USE_S_AXI_HP1", "CONFIG.PCW_S_AXI_HP1_DATA_WIDTH")):
        storage = {"conv2": "uram", "fc1": "ddr"} if board == "kv260" else {"conv1": "ram", "fc1": "ddr"}
        project = _project(tmp_path / board, board=board, clock=clock, storage=storage)
        code, calls = run_vivado_tcl(project, tmp_path / board)
        assert code == 0
        ps = _props(calls, "/ps")
        assert ps[use] == "1" and ps[width] == "64"
        autos = {c[-1]: tkinter.Tcl().splitlist(c[4]) for c in calls
                 if c[0] == "apply_bd_automation" and c[2].endswith("axi4")}
        assert autos["/encoder/m_axi_gmem"][:2] == ("Slave", port)
        assert autos["/dma/M_AXI_MM2S"][:2] == ("Slave", port.replace("HP1", "HP0"))
        names = [c[0] for c in calls]
        assert max(i for i, n in enumerate(names) if n == "apply_bd_automation") < names.index("assign_bd_address")


def test_negative_slack_is_a_failure_the_user_sees(tmp_path):
    project = _project(tmp_path)
    code, _ = run_vivado_tcl(project, tmp_path, wns=-0.4)
    assert code == 3
    assert "WNS -0.4 ns" in (project / "bitstream" / "timing.txt").read_text()
    code, _ = run_vivado_tcl(project, tmp_path, whs=-0.01)          # hold too
    assert code == 3
    code, _ = run_vivado_tcl(project, tmp_path, wns="{}")           # no slack read back: not a pass
    assert code == 3


def test_a_missing_hardware_handoff_stops_the_script(tmp_path):
    project = _project(tmp_path)
    code, calls = run_vivado_tcl(project, tmp_path, hwh=False)
    assert code == 2 and not (project / "bitstream" / "pbdcae.hwh").exists()


def test_an_unknown_tcl_option_is_refused(tmp_path):
    project = _project(tmp_path)
    code, calls = run_vivado_tcl(project, tmp_path, argv="jbos=3")
    assert code == 2 and not any(c[0] == "create_project" for c in calls)


def _make(project, target, path, *args):
    env = {**os.environ, "PATH": path}
    return subprocess.run(["make", "-s", target, *args], cwd=project, capture_output=True, text=True, env=env)


def test_make_targets_check_their_tools_first(tmp_path):
    project = _project(tmp_path)
    bare = os.path.dirname(shutil.which("make"))            # make itself, but no Xilinx tools
    for target, tool in (("csim", "vitis_hls"), ("ip", "vitis_hls"), ("cosim", "vitis_hls"), ("stage", "vitis_hls"),
                         ("bitstream", "vivado")):
        p = _make(project, target, f"/nonexistent:{bare}:/bin")
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and f"{tool} not on PATH" in lines[0] and "2022.1" in lines[0]
    fake = tmp_path / "bin"
    fake.mkdir()
    for tool in ("vitis_hls", "vivado"):
        (fake / tool).write_text(f"#!/bin/sh\necho {tool} \"$@\" >> {tmp_path}/calls.txt\n")
        (fake / tool).chmod(0o755)
    path = f"{fake}:{bare}:/bin"
    assert _make(project, "csim", path).returncode == 0
    p = _make(project, "stage", path)                        # which stage: the Makefile names the largest ROM's
    assert p.returncode == 2 and "make stage STAGE=" in p.stderr
    assert _make(project, "stage", path, "STAGE=fc1_mvau").returncode == 0
    p = _make(project, "bitstream", path)                    # no IP exported yet
    assert p.returncode == 2 and "run make ip first" in p.stderr
    ip = project / "pbdcae_hls" / "solution1" / "impl" / "ip"
    ip.mkdir(parents=True)
    (ip / "component.xml").write_text("<component/>")
    assert _make(project, "bitstream", path).returncode == 0
    calls = (tmp_path / "calls.txt").read_text().splitlines()
    assert calls == ["vitis_hls -f run_hls.tcl -tclargs csimonly", "vitis_hls -f run_hls.tcl -tclargs top=fc1_mvau",
                     "vivado -mode batch -nojournal -log vivado/build.log -source vivado/build_bd.tcl -tclargs jobs=4"]
    assert _make(project, "clean", path).returncode == 0 and not (project / "pbdcae_hls").exists()


def test_a_project_exported_without_board_has_no_block_design(tmp_path):
    project = _project(tmp_path, board_flow=False)
    assert not (project / "vivado").exists()
    p = _make(project, "bitstream", os.environ["PATH"])
    assert p.returncode == 2 and "exported without --board" in p.stderr and len(p.stderr.strip().splitlines()) == 1
