#include "runtime/latency.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>

#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"
#include "runtime/build_info.h"
#include "runtime/session.h"
#include "runtime/worker_pool.h"

namespace dvr {

double nearest_rank(const std::vector<double>& sorted, double q) {
  const double n = static_cast<double>(sorted.size());
  // ceil(q n) computed with a tolerance, so that e.g. 0.9 * 10 is rank 9, not 10.
  int64_t rank = static_cast<int64_t>(std::ceil(q * n - 1e-9));
  rank = std::clamp<int64_t>(rank, 1, static_cast<int64_t>(sorted.size()));
  return sorted[static_cast<size_t>(rank - 1)];
}

Distribution distribution(std::vector<double> values) {
  Distribution d;
  if (values.empty()) return d;
  std::sort(values.begin(), values.end());
  d.samples = static_cast<int64_t>(values.size());
  d.min = values.front();
  d.max = values.back();
  d.median = nearest_rank(values, 0.5);
  d.p90 = nearest_rank(values, 0.9);
  d.p99 = nearest_rank(values, 0.99);
  d.p999 = nearest_rank(values, 0.999);
  return d;
}

void LatencySamples::add(double cycle, const std::vector<StageTime>& stage_times) {
  if (cycle_ms.empty()) {
    stages.clear();
    for (const StageTime& t : stage_times) stages.push_back(t.stage);
  }
  if (stage_times.size() != stages.size())
    throw Error("latency samples: the stages changed between cycles");
  std::vector<double> row;
  for (size_t k = 0; k < stage_times.size(); ++k) {
    if (stage_times[k].stage != stages[k])
      throw Error("latency samples: the stages changed between cycles");
    row.push_back(stage_times[k].ms);
  }
  cycle_ms.push_back(cycle);
  stage_ms.push_back(std::move(row));
}

Distribution LatencySamples::stage(size_t k) const {
  std::vector<double> v;
  v.reserve(stage_ms.size());
  for (const std::vector<double>& row : stage_ms) v.push_back(row.at(k));
  return distribution(std::move(v));
}

std::string LatencySamples::csv() const {
  std::string out = "cycle,total_ms";
  for (const std::string& s : stages) out += "," + s + "_ms";
  out += "\n";
  char buf[64];
  for (size_t c = 0; c < cycle_ms.size(); ++c) {
    std::snprintf(buf, sizeof buf, "%zu,%.6f", c, cycle_ms[c]);
    out += buf;
    for (double v : stage_ms[c]) {
      std::snprintf(buf, sizeof buf, ",%.6f", v);
      out += buf;
    }
    out += "\n";
  }
  return out;
}

namespace {

void write_distribution(JsonWriter& j, const Distribution& d) {
  j.begin_object().key("samples").value(d.samples).key("min").value(d.min).key("median").value(
      d.median);
  j.key("p90").value(d.p90).key("p99").value(d.p99).key("p99_9").value(d.p999).key("max").value(
      d.max);
  j.end_object();
}

}  // namespace

// "latency_ms": the cycle's and every stage's distribution, and the first cycle.
void write_latency_json(JsonWriter& j, const LatencySamples& l) {
  j.key("latency_ms").begin_object().key("cycle");
  write_distribution(j, l.cycle());
  j.key("first_cycle");
  if (l.first_cycle_ms >= 0)
    j.value(l.first_cycle_ms);
  else
    j.null();
  j.key("deadline");
  if (l.deadline_ms > 0) {
    j.begin_object().key("ms").value(l.deadline_ms).key("overruns").value(l.deadline_overruns);
    j.key("stopped").value(l.deadline_stops).end_object();
  } else {
    j.null();
  }
  j.key("stages").begin_object();
  for (size_t k = 0; k < l.stages.size(); ++k) {
    j.key(l.stages[k]);
    write_distribution(j, l.stage(k));
  }
  j.end_object().end_object();
}

// The CPU's name as the kernel reports it (x86: "model name"; aarch64: implementer and part).
std::string cpu_model_name() {
  std::ifstream f("/proc/cpuinfo");
  std::string line, implementer, part;
  while (std::getline(f, line)) {
    const size_t colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::string key = line.substr(0, colon), value = line.substr(colon + 1);
    while (!key.empty() && (key.back() == ' ' || key.back() == '\t')) key.pop_back();
    while (!value.empty() && value.front() == ' ') value.erase(0, 1);
    if (key == "model name" && !value.empty()) return value;
    if (key == "CPU implementer" && implementer.empty()) implementer = value;
    if (key == "CPU part" && part.empty()) part = value;
  }
  if (!implementer.empty()) return "implementer " + implementer + " part " + part;
  return "unknown";
}

// The CPUs this process may run on, as a list such as "0-3,6".
std::string affinity_list() {
  const std::vector<int> cpus = usable_cpus();
  return cpus.empty() ? "unknown" : format_cpu_list(cpus);
}

// "provenance": what ran, where and how, so that two runs can be told apart.
void write_provenance_json(JsonWriter& j, const Session& s) {
  const BuildInfo& b = build_info();
  char crc[9];
  std::snprintf(crc, sizeof crc, "%08x", s.model().metadata_crc32());
  j.key("provenance").begin_object();
  j.key("version").value(b.version).key("revision").value(b.revision);
  j.key("compiler").value(b.compiler).key("flags").value(b.flags);
  j.key("cpu").value(cpu_model_name()).key("cpu_features").value(describe_cpu(host_cpu_features()));
  j.key("level").value(level_name(s.plan().options().level));
  j.key("profile")
      .value(profile_name(s.plan().options().profile))
      .key("threads")
      .value(s.threads());
  j.key("affinity").value(affinity_list()).key("model_metadata_crc32").value(crc);
  j.end_object();
}

}  // namespace dvr
