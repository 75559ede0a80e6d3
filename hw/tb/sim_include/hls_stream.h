// C-simulation stand-in for Xilinx's hls::stream, with the same interface.
//
// The g++ C-sim always uses this header (Vitis HLS's own csim uses its own):
// it checks what a hardware FIFO cannot report.
//  * A read from an empty stream throws hls_sim::StreamError -- in hardware the
//    stage would stall forever.
//  * A stream destroyed while it still holds data (a stage wrote more than the
//    next one read, visible when the top function returns) is recorded;
//    hls_sim::check_clean() turns the records into a StreamError after a frame.
// Streams are unbounded queues, as in Xilinx's sequential C-sim.
//
// It also records schedules for the cycle model (pbdcae_gen/hls/dataflow.py): between
// begin_stage() and end_stage() every kernel loop iteration is counted (the kernels
// call PBDCAE_LOOP_ITERATION() first thing in each pipelined loop body) and every read
// and write is logged with the iteration it happened in.
#ifndef PBDCAE_SIM_HLS_STREAM_H
#define PBDCAE_SIM_HLS_STREAM_H
#define PBDCAE_CHECKING_STREAMS 1

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <deque>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace hls_sim {

struct StreamError : std::runtime_error {
    explicit StreamError(const std::string& what) : std::runtime_error(what) {}
};

inline std::vector<std::string>& leftover_records() {
    static std::vector<std::string> records;
    return records;
}

// Throws if any stream was destroyed holding data since the last call.
inline void check_clean() {
    std::vector<std::string>& rec = leftover_records();
    if (rec.empty()) return;
    std::string msg = rec.front();
    if (rec.size() > 1) msg += " (and " + std::to_string(rec.size() - 1) + " more)";
    rec.clear();
    throw StreamError(msg);
}

inline void forget_leftovers() { leftover_records().clear(); }

// ---- schedule recording
struct StageRecord {
    uint64_t trips;
    std::vector<int64_t> reads, writes;   // loop iteration of each read of its input / write of its output
};

struct Recorder {
    bool on = false;
    uint64_t iterations = 0;
    std::map<std::string, std::vector<int64_t> > reads, writes;   // by stream name
};

inline Recorder& recorder() {
    static Recorder r;
    return r;
}

inline void tick() {
    if (recorder().on) recorder().iterations++;
}

inline void begin_stage() {
    Recorder& r = recorder();
    r.on = true;
    r.iterations = 0;
    r.reads.clear();
    r.writes.clear();
}

inline StageRecord end_stage(const std::string& in_stream, const std::string& out_stream) {
    Recorder& r = recorder();
    r.on = false;
    StageRecord s;
    s.trips = r.iterations;
    s.reads = r.reads[in_stream];
    s.writes = r.writes[out_stream];
    return s;
}

inline void log_op(bool is_read, const std::string& stream) {
    Recorder& r = recorder();
    if (!r.on) return;
    // the iteration the operation belongs to: the one counted last
    (is_read ? r.reads : r.writes)[stream].push_back((int64_t)r.iterations - 1);
}

}  // namespace hls_sim

#define PBDCAE_LOOP_ITERATION() hls_sim::tick()

namespace hls {

template <typename T>
class stream {
  public:
    stream() : name_("unnamed") {}
    explicit stream(const char* name) : name_(name) {}
    explicit stream(const std::string& name) : name_(name) {}
    stream(const stream&) = delete;
    stream& operator=(const stream&) = delete;
    ~stream() {
        if (!queue_.empty()) {
            std::string msg = "hls::stream '" + name_ + "' destroyed with " +
                              std::to_string(queue_.size()) + " unread word(s)";
            std::fprintf(stderr, "C-SIM ERROR: %s\n", msg.c_str());
            hls_sim::leftover_records().push_back(msg);
        }
    }

    T read() {
        if (queue_.empty()) {
            std::fprintf(stderr, "C-SIM ERROR: read from empty hls::stream '%s'\n", name_.c_str());
            throw hls_sim::StreamError("read from empty hls::stream '" + name_ + "'");
        }
        T value = queue_.front();
        queue_.pop_front();
        hls_sim::log_op(true, name_);
        return value;
    }
    void read(T& value) { value = read(); }
    bool read_nb(T& value) {
        if (queue_.empty()) return false;
        value = read();
        return true;
    }
    void write(const T& value) {
        queue_.push_back(value);
        hls_sim::log_op(false, name_);
    }
    bool write_nb(const T& value) {
        write(value);
        return true;
    }
    void operator>>(T& value) { value = read(); }
    void operator<<(const T& value) { write(value); }
    bool empty() const { return queue_.empty(); }
    bool full() const { return false; }
    std::size_t size() const { return queue_.size(); }
    const std::string& name() const { return name_; }

  private:
    std::string name_;
    std::deque<T> queue_;
};

}  // namespace hls
#endif
