// Cycle model of a DATAFLOW chain of II=1 loops (pbdcae_gen/hls/dataflow.py drives it).
//
// Each stage is one pipelined loop.  Iteration i issues at cycle t(i) >= t(i-1) + 1 and
// only when what it needs is there: the word it reads must have been committed by the
// producer (visible the cycle after), and the word it writes needs a free slot (the
// consumer read the word `depth` places earlier, freeing the slot the cycle after).  A
// write issued at t commits at t + latency (the loop's pipeline depth).  Only the
// iterations that read or write are listed ("events"); between two events a stage runs
// one iteration per cycle.  Frames follow each other: with ap_ctrl_chain a stage restarts
// `restart` cycles after its last iteration; without it (ap_ctrl_hs) every stage waits
// until the whole region finished the previous frame.  The source (the AXI DMA) offers one
// beat per cycle, the sink takes one per cycle.
//
// The recursion has a unique solution (every dependency points at an earlier word), found
// here by letting each stage advance as far as its inputs allow, in any order, until all
// are done or none can move: a deadlock, reported with the stage, stream and word it waits on.
// The order is a worklist (a stopped stage waits for a neighbour to move); any order gives the
// same times, tests/test_dataflow.py checks it against a plain round-robin.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

namespace py = pybind11;
typedef int64_t i64;

namespace {

const i64 kUnknown = -1;

struct Stage {
    std::vector<i64> iters, rtok, wtok;   // one frame's events
    i64 trips, latency, in, out;          // fifo indices, -1: source / sink
    i64 reads, writes;                    // words per frame
    // progress
    i64 next = 0;                         // events done (over all frames)
    i64 t_prev = -1, g_prev = -1;
    i64 read_stall = 0, write_stall = 0, frame_stall = 0;
    std::vector<i64> done;                // per frame: cycle its last iteration's results are out
};

struct Fifo {
    i64 depth;                            // 0: unbounded
    std::vector<i64> commit, read;        // per word (over all frames)
};

std::vector<i64> as_vec(const py::handle& h) {
    py::array_t<i64, py::array::c_style | py::array::forcecast> a = py::cast<py::array>(h);
    return std::vector<i64>(a.data(), a.data() + a.size());
}

}  // namespace

py::dict run_model(py::list stage_specs, py::array_t<i64> depths_in, i64 frames, i64 restart, bool overlap) {
    std::vector<Stage> st;
    for (auto h : stage_specs) {
        py::dict d = py::cast<py::dict>(h);
        Stage s;
        s.iters = as_vec(d["iters"]);
        s.rtok = as_vec(d["rtok"]);
        s.wtok = as_vec(d["wtok"]);
        s.trips = py::cast<i64>(d["trips"]);
        s.latency = py::cast<i64>(d["latency"]);
        s.in = py::cast<i64>(d["in"]);
        s.out = py::cast<i64>(d["out"]);
        s.reads = py::cast<i64>(d["reads"]);
        s.writes = py::cast<i64>(d["writes"]);
        s.done.assign(frames, kUnknown);
        st.push_back(s);
    }
    std::vector<Fifo> ff;
    auto depths = depths_in.unchecked<1>();
    for (py::ssize_t k = 0; k < depths.shape(0); k++) {
        Fifo f;
        f.depth = depths(k);
        ff.push_back(f);
    }
    for (auto& s : st) {
        if (s.out >= 0) ff[s.out].commit.reserve(s.writes * frames);
        if (s.in >= 0) ff[s.in].read.reserve(s.reads * frames);
    }
    std::vector<i64> region_done(frames, kUnknown);
    const i64 n = (i64)st.size();
    // A worklist of stages that may advance: a stage that stops is woken only by a neighbour's
    // progress (its producer commits a word, its consumer frees a slot) or, without overlap, by a
    // finished frame; with 2-word FIFOs a round-robin sweep visits each stage ~3x per event.
    std::vector<i64> work;
    std::vector<char> queued(n, 1);
    for (i64 si = n - 1; si >= 0; si--) work.push_back(si);
    auto wake = [&](i64 si) {
        if (si >= 0 && si < n && !queued[si]) { queued[si] = 1; work.push_back(si); }
    };
    while (!work.empty()) {
        const i64 si = work.back();
        work.pop_back();
        queued[si] = 0;
        {
            Stage& s = st[si];
            const i64 E = (i64)s.iters.size(), total = E * frames;
            const i64 before = s.next;
            bool frame_finished = false;
            while (s.next < total) {
                const i64 f = s.next / E, j = s.next % E;
                const i64 g = f * (s.trips + restart) + s.iters[j];      // global iteration
                const i64 base = (s.t_prev < 0) ? g : s.t_prev + (g - s.g_prev);
                i64 t = base, why = 0;                                     // 1 read, 2 write, 3 frame
                if (s.rtok[j] >= 0) {
                    const i64 k = f * s.reads + s.rtok[j];
                    i64 avail;
                    if (s.in < 0) {
                        avail = k + 1;                                     // DMA: beat k at cycle k
                    } else {
                        const Fifo& q = ff[s.in];
                        if ((i64)q.commit.size() <= k) break;              // producer has not written it
                        avail = q.commit[k] + 1;
                    }
                    if (avail > t) { t = avail; why = 1; }
                }
                if (s.wtok[j] >= 0 && s.out >= 0 && ff[s.out].depth > 0) {
                    const Fifo& q = ff[s.out];
                    const i64 k = f * s.writes + s.wtok[j];
                    if (k >= q.depth) {
                        if ((i64)q.read.size() <= k - q.depth) break;      // its slot is still taken
                        const i64 room = q.read[k - q.depth] + 1 - s.latency;
                        if (room > t) { t = room; why = 2; }
                    }
                }
                if (!overlap && f > 0 && j == 0) {
                    if (region_done[f - 1] == kUnknown) break;
                    const i64 start = region_done[f - 1] + restart;
                    if (start > t) { t = start; why = 3; }
                }
                const i64 stall = t - base;
                if (why == 1) s.read_stall += stall;
                else if (why == 2) s.write_stall += stall;
                else if (why == 3) s.frame_stall += stall;
                if (s.rtok[j] >= 0 && s.in >= 0) ff[s.in].read.push_back(t);
                if (s.wtok[j] >= 0 && s.out >= 0) ff[s.out].commit.push_back(t + s.latency);
                if (s.iters[j] == s.trips - 1) {
                    s.done[f] = t + s.latency;
                    bool region = true;
                    i64 latest = 0;
                    for (auto& o : st) {
                        if (o.done[f] == kUnknown) { region = false; break; }
                        latest = std::max(latest, o.done[f]);
                    }
                    if (region) { region_done[f] = latest; frame_finished = true; }
                }
                s.t_prev = t;
                s.g_prev = g;
                s.next++;
            }
            if (s.next > before) {
                wake(si - 1);                    // it may have freed a slot its producer waits for
                wake(si + 1);                    // ... or committed a word its consumer waits for
            }
            if (frame_finished && !overlap)
                for (i64 o = 0; o < n; o++) wake(o);
        }
    }
    py::dict out;
    py::list done, busy, rstall, wstall, fstall, blocked;
    for (auto& s : st) {
        py::list d;
        for (i64 v : s.done) d.append(v);
        done.append(d);
        busy.append(s.trips * frames);
        rstall.append(s.read_stall);
        wstall.append(s.write_stall);
        fstall.append(s.frame_stall);
        const i64 E = (i64)s.iters.size();
        if (s.next < E * frames) {
            const i64 f = s.next / E, j = s.next % E;
            py::dict b;
            b["frame"] = f;
            b["iteration"] = s.iters[j];
            b["read_word"] = s.rtok[j] >= 0 ? f * s.reads + s.rtok[j] : -1;
            b["write_word"] = s.wtok[j] >= 0 ? f * s.writes + s.wtok[j] : -1;
            blocked.append(b);
        } else {
            blocked.append(py::none());
        }
    }
    py::list high, written, taken;
    for (auto& q : ff) {
        // occupancy right after each commit: words committed minus slots freed by then
        i64 best = 0;
        size_t r = 0;
        for (size_t k = 0; k < q.commit.size(); k++) {
            while (r < q.read.size() && q.read[r] + 1 <= q.commit[k]) r++;
            best = std::max(best, (i64)(k + 1 - r));
        }
        high.append(best);
        written.append((i64)q.commit.size());
        taken.append((i64)q.read.size());
    }
    out["done"] = done;
    out["busy"] = busy;
    out["read_stall"] = rstall;
    out["write_stall"] = wstall;
    out["frame_stall"] = fstall;
    out["blocked"] = blocked;
    out["high_water"] = high;
    out["written"] = written;
    out["read"] = taken;
    return out;
}

PYBIND11_MODULE(pbdcae_cycle_model, m) {
    m.doc() = "cycle model of a DATAFLOW chain of II=1 loops (pbdcae_gen/hls/dataflow.py)";
    m.def("run_model", &run_model, py::arg("stages"), py::arg("depths"), py::arg("frames"), py::arg("restart"),
          py::arg("overlap"));
}
