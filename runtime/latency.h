#pragma once
// Per-cycle latency samples and their order statistics: what `diffvla run --repeat N` reports and
// what a latency budget is checked against. One statistic family throughout: order statistics
// (nearest rank) of the same samples, never a mean beside a median.
#include <string>
#include <vector>

#include "graph/json.h"
#include "runtime/planning_result.h"

namespace dvr {

class Session;

// Order statistics of a sample by the nearest-rank rule: the q-quantile is the ceil(q n)-th
// smallest value (so the median of an even count is the lower middle value, p99 of 100 samples
// the 99th smallest and p99.9 of fewer than 1000 samples the maximum). An empty sample gives
// samples = 0 and zeros.
struct Distribution {
  int64_t samples = 0;
  double min = 0, median = 0, p90 = 0, p99 = 0, p999 = 0, max = 0;
};
Distribution distribution(std::vector<double> values);

// The nearest-rank q-quantile (0 < q <= 1) of `sorted` (ascending, not empty).
double nearest_rank(const std::vector<double>& sorted, double q);

// The times of a timed run: the first cycle after compile on its own, then one entry per timed
// cycle with its total and each stage's time (the sum of its nodes' times in that cycle).
struct LatencySamples {
  double first_cycle_ms = -1;  // < 0: not measured
  std::vector<std::string> stages;
  std::vector<double> cycle_ms;
  std::vector<std::vector<double>> stage_ms;  // [cycle][stage], in the order of `stages`
  double deadline_ms = 0;          // the per-cycle deadline, 0: none
  int64_t deadline_overruns = 0;   // timed cycles that passed it
  int64_t deadline_stops = 0;      // ... and were stopped

  // Appends one cycle; the stage names must be those of the first cycle added, in its order.
  void add(double cycle, const std::vector<StageTime>& stage_times);
  Distribution cycle() const { return distribution(cycle_ms); }
  Distribution stage(size_t k) const;
  // One row per cycle: "cycle,total_ms,<stage>_ms,...", then the values (milliseconds).
  std::string csv() const;
};

// "latency_ms": {"cycle": distribution, "first_cycle": ms or null, "stages": {name: distribution}},
// each distribution {"samples", "min", "median", "p90", "p99", "p99_9", "max"}.
void write_latency_json(JsonWriter& j, const LatencySamples& samples);

// "provenance": version, git revision, compiler and flags of the build; the CPU's name and
// features; the session's ISA level, profile, threads; this process's CPU affinity; the model
// file's metadata CRC-32 (which covers every tensor's CRC).
void write_provenance_json(JsonWriter& j, const Session& s);

// The CPU's name as the kernel reports it (x86 "model name"; aarch64 implementer and part).
std::string cpu_model_name();
// The CPUs this process may run on, as a list such as "0-3,6".
std::string affinity_list();

}  // namespace dvr
