// pybind11 binding of the C-simulation: feed frames from Python, read every layer
// boundary.  Built per generated project (the weights are compiled in); the
// module name comes from -DPBDCAE_MODULE so several projects load side by side.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>

#include "tb_chain.h"

namespace py = pybind11;
using namespace pbdcae_tb;

namespace {

const uint8_t* frame_pointer(const py::array& frame) {
    if (!py::isinstance<py::array_t<uint8_t> >(frame) || frame.ndim() != 3 || frame.shape(0) != kHeight ||
        frame.shape(1) != kWidth || frame.shape(2) != 3)
        throw py::value_error("frame: expected a uint8 array of shape (" + std::to_string(kHeight) + ", " +
                              std::to_string(kWidth) + ", 3)");
    if (!(frame.flags() & py::array::c_style)) throw py::value_error("frame: expected a C-contiguous array");
    return static_cast<const uint8_t*>(frame.data());
}

py::array_t<int32_t> to_numpy(const std::vector<int32_t>& v) {
    py::array_t<int32_t> a(v.size());
    std::copy(v.begin(), v.end(), a.mutable_data());
    return a;
}

// Runs fn; a stream violation (or any C++ error) leaves no stale records behind.
template <typename Fn>
auto guarded(Fn fn) -> decltype(fn()) {
    try {
        auto result = fn();
        check_streams_clean();
        return result;
    } catch (...) {
        forget_stream_errors();
        throw;
    }
}

}  // namespace

PYBIND11_MODULE(PBDCAE_MODULE, m) {
    m.doc() = "g++ C-simulation of a generated PB-DCAE encoder";
    py::register_exception<hls_sim::StreamError>(m, "StreamError", PyExc_RuntimeError);
    m.attr("height") = kHeight;
    m.attr("width") = kWidth;
    m.attr("features") = kFeatures;
    py::list names;
    for (unsigned i = 0; i < kNumBoundaries; i++) names.append(py::make_tuple(kBoundaryNames[i], kBoundarySizes[i]));
    m.attr("boundaries") = names;

    m.def("run_layers", [](py::array frame) {
        const uint8_t* px = frame_pointer(frame);
        Boundaries b = guarded([&] {
            Boundaries got;
            run_stages(px, got);
            return got;
        });
        py::dict out;
        for (Boundaries::const_iterator it = b.begin(); it != b.end(); ++it) out[py::str(it->first)] = to_numpy(it->second);
        return out;
    }, "Every layer boundary of one frame, as flat int32 arrays in stream order.");

    m.def("run_top", [](py::array frame) {
        const uint8_t* px = frame_pointer(frame);
        return to_numpy(guarded([&] { return run_top(px); }));
    }, "The top function pbdcae_encoder on one frame: the feature integers.");
}
