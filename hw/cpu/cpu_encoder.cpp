// Bit-packed CPU encoder: the bundle's binary encoder on a CPU, bit-exact with the golden
// model (golden/encoder.py) and the HLS kernels.  pbdcae_gen/runtime/cpu_encoder.py prepares
// the arrays and drives it (docs/architecture.md, "The CPU encoder").
//
// Representation.  A binary map is H x W pixels of Wc = ceil(C / 64) 64-bit words, channel c in
// bit c % 64 of word c / 64; bit 1 = +1.  Bits past C are 0 in maps and weights alike, and so are
// the taps outside the map (-1, the padding the training uses), so XOR never counts them.  A
// binary layer's weights (and a conv's window, gathered per pixel) are its fan-in packed densely
// in the golden model's order: bit t*C + c for tap t = 3*ky + kx; dense layers (row, col, c).
// A binary layer counts disagreements d = popcount(w XOR x) over its fan-in of N lanes; the +-1
// dot product is N - 2d, and its threshold test N - 2d >= T becomes d <= dmax = floor((N - T) / 2),
// precomputed per channel.  The pixel layer (conv1) sums +-pixel as int8 x uint8 dot products
// (27 taps padded to 32 bytes) and compares with T itself.  A 3x3/2 max-pool of +-1 is an OR.
//
// Two code paths with identical results: a portable one (scalar popcount) and, chosen at run
// time when the CPU has them, AVX-512 (VPOPCNTDQ for XNOR-popcount over 8 channels at once,
// VNNI for conv1).  Output rows are shared among OpenMP threads.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <chrono>
#include <cstdint>
#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

// The team size for one encoder call only.  The OpenMP runtime is the one torch loaded (one
// libgomp per process), and omp_set_num_threads changes the calling thread's default for every
// later parallel region: left set, a training that asked torch for 1 thread ran on 2, its idle
// worker spinning at 50 % of a core.  So the previous value is put back when the call ends.
struct ScopedOmpThreads {
#ifdef _OPENMP
    int previous;
    explicit ScopedOmpThreads(int n) : previous(omp_get_max_threads()) { omp_set_num_threads(n < 1 ? 1 : n); }
    ~ScopedOmpThreads() { omp_set_num_threads(previous); }
#else
    explicit ScopedOmpThreads(int) {}
#endif
};

#if defined(__x86_64__)
#include <immintrin.h>
#define PBDCAE_X86 1
#endif

namespace py = pybind11;

namespace {

enum Kind { CONV_PIXEL = 0, CONV_BINARY = 1, POOL = 2, DENSE_BINARY = 3, DENSE_INTEGER = 4 };

struct Layer {
    int kind;
    int h, w, cin, cout;        // input map (dense: h = w = 1, cin = N inputs as one pixel)
    int wc_in, wc_out;          // words per input / output pixel
    int k;                      // weight words per channel (binary), bytes per channel (pixel: 32)
    int cout_pad;               // cout rounded up to 16 (the vector paths' channel groups)
    std::vector<uint64_t> wrow; // binary: [cout][k]; pixel: unused
    std::vector<uint64_t> wt;   // binary, transposed [k][cout_pad] for the vector path
    std::vector<int8_t> w8;     // pixel: [cout][32] +-1 in fan-in order (ky, kx, c), 0 past 27
    std::vector<int32_t> w8t;   // pixel, vector path: [9 groups][cout_pad] of 4 int8; group 3*ky + j holds
                                // bytes 4j..4j+3 of window row ky's 12 (9 taps + 3 zero)
    std::vector<int32_t> thr;   // binary: dmax per channel; pixel: T per channel; integer: N
};

bool cpu_has_avx512() {
#ifdef PBDCAE_X86
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
           __builtin_cpu_supports("avx512vpopcntdq") && __builtin_cpu_supports("avx512vnni");
#else
    return false;
#endif
}

inline void set_bit(uint64_t* words, int c) { words[c >> 6] |= (uint64_t)1 << (c & 63); }

// ------------------------------------------------------------------ helpers
// A copy of a map with a one-pixel border of zero words (pixel value 0 / -1 bits): the
// three taps of a window row are then contiguous, no tap needs a bounds check.
template <typename T>
void pad_map(const T* in, int h, int w, int per_pixel, std::vector<T>& out) {
    const int pw = w + 2;
    out.assign((size_t)(h + 2) * pw * per_pixel, 0);
    for (int y = 0; y < h; y++)
        std::memcpy(&out[((size_t)(y + 1) * pw + 1) * per_pixel], in + (size_t)y * w * per_pixel,
                    (size_t)w * per_pixel * sizeof(T));
}

// the 27 bytes of the 3x3x3 window at (y, x) of the padded frame, then 5 zero bytes
inline void pixel_patch(const uint8_t* padded, int w, int y, int x, uint8_t patch[32]) {
    const int pw = w + 2;
    for (int ky = 0; ky < 3; ky++) std::memcpy(patch + 9 * ky, padded + ((size_t)(y + ky) * pw + x) * 3, 9);
    std::memset(patch + 27, 0, 5);
}

// ORs the low `count` bits of mask into the packed output at channel c0 (c0 % 16 == 0)
inline void put_bits(uint64_t* o, int c0, uint32_t mask, int count) {
    if (count < 16) mask &= (1u << count) - 1;
    o[c0 >> 6] |= (uint64_t)mask << (c0 & 63);
}

// ------------------------------------------------------------------ portable path
void conv_pixel_portable(const Layer& L, const uint8_t* padded, uint64_t* out, int y) {
    uint8_t patch[32];
    for (int x = 0; x < L.w; x++) {
        pixel_patch(padded, L.w, y, x, patch);
        uint64_t* o = out + (size_t)(y * L.w + x) * L.wc_out;
        for (int co = 0; co < L.cout; co++) {
            const int8_t* wr = &L.w8[(size_t)co * 32];
            int32_t acc = 0;
            for (int i = 0; i < 27; i++) acc += (int32_t)wr[i] * (int32_t)patch[i];
            if (acc >= L.thr[co]) set_bit(o, co);
        }
    }
}

// d per channel over `rows` runs of `run` contiguous words (the window rows of a padded map, or
// one run for a dense layer); row r starts at rowp[r] and uses weight words [r * run, (r+1) * run).
// Cloned for CPUs with the POPCNT instruction (baseline x86-64 has none), picked at load time.
#ifdef PBDCAE_X86
__attribute__((target_clones("popcnt", "default")))
#endif
void binary_channels_portable(const Layer& L, const uint64_t* const* rowp, int rows, int run, uint64_t* o) {
    for (int co = 0; co < L.cout; co++) {
        const uint64_t* wr = &L.wrow[(size_t)co * L.k];
        int d = 0;
        for (int r = 0; r < rows; r++)
            for (int i = 0; i < run; i++) d += __builtin_popcountll(wr[r * run + i] ^ rowp[r][i]);
        if (d <= L.thr[co]) set_bit(o, co);
    }
}

// ------------------------------------------------------------------ AVX-512 path
#ifdef PBDCAE_X86
// conv1 with VNNI: each window row's 9 bytes are read as three 4-byte groups straight from the
// padded frame (the 3 bytes past them belong to the next pixel; their weights are 0), every
// group broadcast to all lanes and multiplied with that group of 16 channels' weights.
__attribute__((target("avx512f,avx512bw,avx512vnni")))
void conv_pixel_avx512(const Layer& L, const uint8_t* padded, uint64_t* out, int y) {
    const size_t pw3 = (size_t)(L.w + 2) * 3;
    for (int x = 0; x < L.w; x++) {
        uint64_t* o = out + (size_t)(y * L.w + x) * L.wc_out;
        int32_t g4[9];
        for (int ky = 0; ky < 3; ky++) std::memcpy(&g4[3 * ky], padded + (y + ky) * pw3 + (size_t)x * 3, 12);
        for (int c0 = 0; c0 < L.cout_pad; c0 += 32) {
            __m512i a0 = _mm512_setzero_si512(), a1 = _mm512_setzero_si512();
            const int32_t* wg = &L.w8t[c0];
            for (int g = 0; g < 9; g++, wg += L.cout_pad) {
                const __m512i px = _mm512_set1_epi32(g4[g]);
                a0 = _mm512_dpbusd_epi32(a0, px, _mm512_loadu_si512(wg));
                a1 = _mm512_dpbusd_epi32(a1, px, _mm512_loadu_si512(wg + 16));
            }
            put_bits(o, c0, _mm512_cmpge_epi32_mask(a0, _mm512_loadu_si512(&L.thr[c0])), L.cout - c0);
            if (c0 + 16 < L.cout)
                put_bits(o, c0 + 16, _mm512_cmpge_epi32_mask(a1, _mm512_loadu_si512(&L.thr[c0 + 16])), L.cout - c0 - 16);
        }
    }
}

// G groups of 16 channels in one pass over the input words: each word is broadcast once.
// Always inlined into its (same-target) caller, so the accumulators stay in registers.
template <int G>
__attribute__((target("avx512f,avx512bw,avx512vpopcntdq"), always_inline))
inline void binary_groups_avx512(const Layer& L, const uint64_t* const* rowp, int rows, int run, int c0,
                                 uint64_t* o) {
    __m512i d[2 * G];
    for (int g = 0; g < 2 * G; g++) d[g] = _mm512_setzero_si512();
    for (int r = 0; r < rows; r++) {
        const uint64_t* xr = rowp[r];
        const uint64_t* wr = &L.wt[(size_t)r * run * L.cout_pad + c0];
        for (int i = 0; i < run; i++, wr += L.cout_pad) {
            const __m512i x = _mm512_set1_epi64((long long)xr[i]);
            for (int g = 0; g < 2 * G; g++)
                d[g] = _mm512_add_epi64(d[g], _mm512_popcnt_epi64(_mm512_xor_si512(_mm512_loadu_si512(wr + 8 * g), x)));
        }
    }
    for (int g = 0; g < G; g++) {
        const int c = c0 + 16 * g;
        const __m256i lo = _mm512_cvtepi64_epi32(d[2 * g]), hi = _mm512_cvtepi64_epi32(d[2 * g + 1]);
        const __m512i dd = _mm512_inserti64x4(_mm512_castsi256_si512(lo), hi, 1);
        put_bits(o, c, _mm512_cmple_epi32_mask(dd, _mm512_loadu_si512(&L.thr[c])), L.cout - c);
    }
}

__attribute__((target("avx512f,avx512bw,avx512vpopcntdq"), always_inline))
inline void binary_channels_avx512(const Layer& L, const uint64_t* const* rowp, int rows, int run, uint64_t* o) {
    int c0 = 0;
    for (; c0 + 64 <= L.cout_pad; c0 += 64) binary_groups_avx512<4>(L, rowp, rows, run, c0, o);
    switch ((L.cout_pad - c0) / 16) {
        case 3: binary_groups_avx512<3>(L, rowp, rows, run, c0, o); break;
        case 2: binary_groups_avx512<2>(L, rowp, rows, run, c0, o); break;
        case 1: binary_groups_avx512<1>(L, rowp, rows, run, c0, o); break;
        default: break;
    }
}
__attribute__((target("avx512f,avx512bw,avx512vpopcntdq")))
void dense_channels_avx512(const Layer& L, const uint64_t* const* rowp, int rows, int run, uint64_t* o) {
    binary_channels_avx512(L, rowp, rows, run, o);
}

// one output row of a binary conv, the vector path.  The portable loop in Encoder::conv_binary
// repeats its shape on purpose: the always-inline AVX-512 kernels inline only into a function
// compiled for that target, and the portable path must not be.: window gathered (dense when C % 64 != 0)
__attribute__((target("avx512f,avx512bw,avx512vpopcntdq")))
void conv_binary_row_avx512(const Layer& L, const uint64_t* padded, size_t row_words, int y, uint64_t* out,
                            uint64_t* col);
#endif

// gathers the window of (y, x) densely into col (L.k + 1 words): bit t*C + c for tap t = 3*ky + kx
inline void gather_dense(const Layer& L, const uint64_t* const* rowp, uint64_t* col) {
    std::fill(col, col + L.k + 1, 0);
    size_t pos = 0;
    for (int ky = 0; ky < 3; ky++)
        for (int kx = 0; kx < 3; kx++) {
            const uint64_t* tap = rowp[ky] + (size_t)kx * L.wc_in;
            for (int j = 0; j < L.wc_in; j++) {
                const int bits = std::min(64, L.cin - 64 * j);
                const uint64_t v = tap[j];
                const int off = (int)(pos & 63);
                col[pos >> 6] |= v << off;
                if (off + bits > 64) col[(pos >> 6) + 1] |= v >> (64 - off);
                pos += bits;
            }
        }
}

#ifdef PBDCAE_X86
void conv_binary_row_avx512(const Layer& L, const uint64_t* padded, size_t row_words, int y, uint64_t* out,
                            uint64_t* col) {
    const bool in_place = L.cin % 64 == 0;
    for (int x = 0; x < L.w; x++) {
        uint64_t* o = out + (size_t)(y * L.w + x) * L.wc_out;
        const uint64_t* rowp[3];
        for (int ky = 0; ky < 3; ky++) rowp[ky] = &padded[(y + ky) * row_words + (size_t)x * L.wc_in];
        if (in_place) {
            binary_channels_avx512(L, rowp, 3, 3 * L.wc_in, o);
        } else {
            gather_dense(L, rowp, col);
            const uint64_t* dense[1] = {col};
            binary_channels_avx512(L, dense, 1, L.k, o);
        }
    }
}
#endif

// ------------------------------------------------------------------ layers
struct Encoder {
    std::vector<Layer> layers;
    bool avx512;

    void channels(const Layer& L, const uint64_t* const* rowp, int rows, int run, uint64_t* o) const {
#ifdef PBDCAE_X86
        if (avx512) return dense_channels_avx512(L, rowp, rows, run, o);
#endif
        binary_channels_portable(L, rowp, rows, run, o);
    }

    // Channel counts that are a multiple of 64 fill their words: the three taps of a window row
    // are contiguous in the padded map and are read in place.  Others (conv2 of the paper: 32
    // channels, half a word) are first packed densely, tap after tap, so that no popcount is
    // spent on empty bits: 9 x 32 bits take 5 words instead of 9.
    void conv_binary(const Layer& L, const uint64_t* in, uint64_t* out) const {
        std::vector<uint64_t> padded;
        pad_map(in, L.h, L.w, L.wc_in, padded);
        const size_t row_words = (size_t)(L.w + 2) * L.wc_in;
        const bool in_place = L.cin % 64 == 0;
#pragma omp parallel
        {
            std::vector<uint64_t> col((size_t)L.k + 1);
#pragma omp for schedule(static)
            for (int y = 0; y < L.h; y++) {
#ifdef PBDCAE_X86
                if (avx512) {
                    conv_binary_row_avx512(L, padded.data(), row_words, y, out, col.data());
                    continue;
                }
#endif
                for (int x = 0; x < L.w; x++) {
                    uint64_t* o = out + (size_t)(y * L.w + x) * L.wc_out;
                    const uint64_t* rowp[3];
                    for (int ky = 0; ky < 3; ky++) rowp[ky] = &padded[(y + ky) * row_words + (size_t)x * L.wc_in];
                    if (in_place) {
                        binary_channels_portable(L, rowp, 3, 3 * L.wc_in, o);
                    } else {
                        gather_dense(L, rowp, col.data());
                        const uint64_t* dense[1] = {col.data()};
                        binary_channels_portable(L, dense, 1, L.k, o);
                    }
                }
            }
        }
    }

    void conv_pixel(const Layer& L, const uint8_t* px, uint64_t* out) const {
        std::vector<uint8_t> padded;
        pad_map(px, L.h, L.w, 3, padded);
        padded.resize(padded.size() + 4, 0);   // the vector path reads 3 bytes past a window row
#pragma omp parallel for schedule(static)
        for (int y = 0; y < L.h; y++) {
#ifdef PBDCAE_X86
            if (avx512) {
                conv_pixel_avx512(L, padded.data(), out, y);
                continue;
            }
#endif
            conv_pixel_portable(L, padded.data(), out, y);
        }
    }

    // OR of the three input rows first (a loop the compiler vectorizes), then of three columns
    static void pool(const Layer& L, const uint64_t* in, uint64_t* out) {
        const int ho = (L.h - 3) / 2 + 1, wo = (L.w - 3) / 2 + 1, wc = L.wc_in;
        const size_t row = (size_t)L.w * wc;
        std::vector<uint64_t> v(row);
        for (int y = 0; y < ho; y++) {
            const uint64_t* r0 = in + (size_t)(2 * y) * row;
            for (size_t i = 0; i < row; i++) v[i] = r0[i] | r0[i + row] | r0[i + 2 * row];
            uint64_t* o = out + (size_t)y * wo * wc;
            for (int x = 0; x < wo; x++)
                for (int j = 0; j < wc; j++)
                    o[(size_t)x * wc + j] = v[(size_t)(2 * x) * wc + j] | v[(size_t)(2 * x + 1) * wc + j] |
                                            v[(size_t)(2 * x + 2) * wc + j];
        }
    }

    void dense(const Layer& L, const uint64_t* in, uint64_t* out_bits, int32_t* out_ints) const {
        if (L.kind == DENSE_BINARY) {
            const uint64_t* rowp[1] = {in};
            channels(L, rowp, 1, L.k, out_bits);
            return;
        }
        const int n = L.thr[0];
        for (int co = 0; co < L.cout; co++) {
            const uint64_t* wr = &L.wrow[(size_t)co * L.k];
            int d = 0;
            for (int i = 0; i < L.k; i++) d += __builtin_popcountll(wr[i] ^ in[i]);
            out_ints[co] = n - 2 * d;
        }
    }

    // every layer's output: packed words, or the final integers
    std::vector<py::array> run(py::array_t<uint8_t, py::array::c_style> frame, bool all_layers, int threads) const {
        std::vector<double> unused;
        return run_timed(frame, all_layers, threads, unused);
    }

    // seconds[i]: wall time of layer i (the per-layer figures of `pbdcae-gen bench cpu`)
    std::vector<py::array> run_timed(py::array_t<uint8_t, py::array::c_style> frame, bool all_layers, int threads,
                                     std::vector<double>& seconds) const {
        const Layer& first = layers.front();
        if (frame.ndim() != 3 || frame.shape(0) != first.h || frame.shape(1) != first.w || frame.shape(2) != 3)
            throw py::value_error("frame: expected uint8 (" + std::to_string(first.h) + ", " +
                                  std::to_string(first.w) + ", 3)");
        const ScopedOmpThreads team(threads);
        std::vector<py::array> outs;
        std::vector<uint64_t> cur, next;
        const uint8_t* px = frame.data();
        seconds.assign(layers.size(), 0.0);
        for (size_t li = 0; li < layers.size(); li++) {
            const Layer& L = layers[li];
            const bool last = li + 1 == layers.size();
            const auto t0 = std::chrono::steady_clock::now();
            if (L.kind == DENSE_INTEGER) {
                py::array_t<int32_t> ints(L.cout);
                dense(L, cur.data(), nullptr, ints.mutable_data());
                outs.push_back(ints);
                seconds[li] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
                break;
            }
            size_t words;
            if (L.kind == POOL) words = (size_t)((L.h - 3) / 2 + 1) * ((L.w - 3) / 2 + 1) * L.wc_in;
            else if (L.kind == DENSE_BINARY) words = L.wc_out;
            else words = (size_t)L.h * L.w * L.wc_out;
            next.assign(words, 0);
            if (L.kind == CONV_PIXEL) conv_pixel(L, px, next.data());
            else if (L.kind == CONV_BINARY) conv_binary(L, cur.data(), next.data());
            else if (L.kind == POOL) pool(L, cur.data(), next.data());
            else dense(L, cur.data(), next.data(), nullptr);
            seconds[li] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            if (all_layers || last) {
                py::array_t<uint64_t> a(words);
                std::memcpy(a.mutable_data(), next.data(), words * sizeof(uint64_t));
                outs.push_back(a);
            }
            cur.swap(next);
        }
        return outs;
    }
};

template <typename T>
std::vector<T> vec(const py::dict& d, const char* key) {
    py::array_t<T, py::array::c_style | py::array::forcecast> a = py::cast<py::array>(d[key]);
    return std::vector<T>(a.data(), a.data() + a.size());
}

Encoder make_encoder(const py::list& specs, const std::string& isa) {
    Encoder e;
    const bool have = cpu_has_avx512();
    if (isa == "avx512" && !have) throw py::value_error("isa avx512: this CPU lacks AVX-512 VPOPCNTDQ/VNNI");
    if (isa != "auto" && isa != "avx512" && isa != "portable")
        throw py::value_error("isa " + isa + ": expected auto, avx512 or portable");
    e.avx512 = isa == "avx512" || (isa == "auto" && have);
    for (auto h : specs) {
        py::dict d = py::cast<py::dict>(h);
        Layer L;
        L.kind = py::cast<int>(d["kind"]);
        L.h = py::cast<int>(d["h"]);
        L.w = py::cast<int>(d["w"]);
        L.cin = py::cast<int>(d["cin"]);
        L.cout = py::cast<int>(d["cout"]);
        L.wc_in = py::cast<int>(d["wc_in"]);
        L.wc_out = py::cast<int>(d["wc_out"]);
        L.k = py::cast<int>(d["k"]);
        L.cout_pad = (L.cout + 15) / 16 * 16;
        L.thr = vec<int32_t>(d, "thr");
        L.thr.resize(std::max<size_t>(L.thr.size(), L.cout_pad), 0);
        if (L.kind == CONV_PIXEL) {
            L.w8 = vec<int8_t>(d, "weights");
            L.cout_pad = (L.cout + 31) / 32 * 32;       // the vector path takes 32 channels a pass
            L.thr.resize(L.cout_pad, 0);
            L.w8t.assign((size_t)9 * L.cout_pad, 0);
            for (int co = 0; co < L.cout; co++)
                for (int ky = 0; ky < 3; ky++) {
                    int8_t row[12] = {0};
                    std::memcpy(row, &L.w8[(size_t)co * 32 + 9 * ky], 9);
                    for (int j = 0; j < 3; j++) {
                        int32_t packed;
                        std::memcpy(&packed, row + 4 * j, 4);
                        L.w8t[(size_t)(3 * ky + j) * L.cout_pad + co] = packed;
                    }
                }
        } else if (L.kind != POOL) {
            L.wrow = vec<uint64_t>(d, "weights");
            if (L.wrow.size() != (size_t)L.cout * L.k) throw py::value_error("weights: wrong size");
            L.wt.assign((size_t)L.k * L.cout_pad, 0);
            for (int co = 0; co < L.cout; co++)
                for (int i = 0; i < L.k; i++) L.wt[(size_t)i * L.cout_pad + co] = L.wrow[(size_t)co * L.k + i];
        }
        e.layers.push_back(L);
    }
    return e;
}

}  // namespace

PYBIND11_MODULE(pbdcae_cpu_encoder, m) {
    m.doc() = "bit-packed CPU encoder, bit-exact with the golden model (pbdcae_gen/runtime/cpu_encoder.py)";
    m.def("has_avx512", &cpu_has_avx512);
    py::class_<Encoder>(m, "Encoder")
        .def(py::init(&make_encoder), py::arg("layers"), py::arg("isa") = "auto")
        .def_readonly("avx512", &Encoder::avx512)
        .def("run", &Encoder::run, py::arg("frame"), py::arg("all_layers") = false, py::arg("threads") = 1)
        .def("layer_seconds", [](const Encoder& e, py::array_t<uint8_t, py::array::c_style> frame, int threads) {
            std::vector<double> s;
            e.run_timed(frame, false, threads, s);
            return s;
        }, py::arg("frame"), py::arg("threads") = 1);
}
