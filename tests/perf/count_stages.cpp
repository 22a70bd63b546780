// Instruction counts per stage of one planning cycle, for the latency-regression gate
// (tests/perf/perf_gate.py runs this under `valgrind --tool=callgrind --collect-atstart=no`).
//
// The session is compiled with one thread at a fixed ISA level (default avx2: valgrind runs no
// AVX-512) and the exact profile, bound to the scene and run once as a warm-up. Then the plan is
// run once more in plan order, one maximal run of consecutive nodes of the same stage
// (runtime/planning_result.h stage_times) at a time: callgrind collects only inside each run and
// dumps its counts with the trigger "stage:<name>:<first node>". The gate sums the dumps per
// stage. stdout is one JSON object: what the counts depend on (compiler, flags, C library, level,
// profile, threads, the model's metadata CRC, the host CPU) and the runs.
//
// Usage: count_stages --model FILE --scene DIR [--level avx2] [--profile exact]
//        count_stages --provenance   (the build's part of that object only, no valgrind needed)
#include <gnu/libc-version.h>

#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

#include "graph/json.h"
#include "kernels/core/error.h"
#include "kernels/core/level.h"
#include "kernels/core/profile.h"
#include "runtime/build_info.h"
#include "runtime/latency.h"
#include "runtime/planning_result.h"
#include "runtime/scene.h"
#include "runtime/session.h"

#if defined(__has_include)
#if __has_include(<valgrind/callgrind.h>)
#include <valgrind/callgrind.h>
#define DVR_HAVE_CALLGRIND 1
#endif
#endif
#ifndef DVR_HAVE_CALLGRIND
#define DVR_HAVE_CALLGRIND 0
#endif

namespace {

struct StageRun {
  std::string stage;
  size_t begin = 0, end = 0;
};

void write_build(dvr::JsonWriter& j) {
  const dvr::BuildInfo& b = dvr::build_info();
  j.key("compiler").value(b.compiler).key("flags").value(b.flags);
  j.key("libc").value(std::string("glibc ") + gnu_get_libc_version());
  j.key("callgrind_header").value(DVR_HAVE_CALLGRIND != 0);
}

int usage() {
  std::fprintf(stderr,
               "usage: count_stages --model FILE --scene DIR [--level avx2] [--profile exact]\n"
               "       count_stages --provenance\n");
  return 2;
}

int run(int argc, char** argv) {
  std::string model, scene_dir, level_arg = "avx2", profile_arg = "exact";
  bool provenance_only = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) throw dvr::Error(a + " needs a value");
      return argv[++i];
    };
    if (a == "--model")
      model = next();
    else if (a == "--scene")
      scene_dir = next();
    else if (a == "--level")
      level_arg = next();
    else if (a == "--profile")
      profile_arg = next();
    else if (a == "--provenance")
      provenance_only = true;
    else
      return usage();
  }
  if (provenance_only) {
    dvr::JsonWriter j;
    j.begin_object();
    write_build(j);
    j.end_object();
    std::printf("%s\n", j.str().c_str());
    return 0;
  }
  if (model.empty() || scene_dir.empty()) return usage();
#if !DVR_HAVE_CALLGRIND
  std::fprintf(stderr,
               "count_stages: built without <valgrind/callgrind.h> (Debian package valgrind): "
               "it cannot count instructions\n");
  return 1;
#else
  if (!RUNNING_ON_VALGRIND) {
    std::fprintf(stderr,
                 "count_stages: not running under valgrind; run it as\n"
                 "  valgrind --tool=callgrind --collect-atstart=no count_stages ...\n"
                 "(tests/perf/perf_gate.py does)\n");
    return 1;
  }
  dvr::SessionOptions so;
  so.threads = 1;
  dvr::Level level;
  if (!dvr::parse_level(level_arg, &level)) throw dvr::Error("unknown level '" + level_arg + "'");
  so.level = level;
  dvr::Profile profile;
  if (!dvr::parse_profile(profile_arg, &profile))
    throw dvr::Error("unknown profile '" + profile_arg + "'");
  so.profile = profile;

  auto s = dvr::Session::load(model);
  const dvr::Scene scene = dvr::load_scene(scene_dir, dvr::model_cameras(s->model()));
  so.calibration = scene.calibration;
  s->compile(so);
  dvr::bind_scene(*s, scene);
  s->run();  // warm-up, not collected

  // Maximal runs of consecutive nodes of one stage, in plan order.
  const size_t n = s->plan().nodes().size();
  std::vector<StageRun> runs;
  for (size_t i = 0; i < n; ++i) {
    std::vector<double> one(n, 0.0);
    one[i] = 1.0;
    std::string stage;
    for (const dvr::StageTime& t : dvr::stage_times(*s, one))
      if (t.ms > 0) stage = t.stage;
    if (runs.empty() || runs.back().stage != stage) runs.push_back({stage, i, i});
    runs.back().end = i + 1;
  }

  std::vector<std::string> triggers;
  for (const StageRun& r : runs) {
    triggers.push_back("stage:" + r.stage + ":" + std::to_string(r.begin));
    CALLGRIND_ZERO_STATS;
    CALLGRIND_TOGGLE_COLLECT;
    s->run_nodes(r.begin, r.end);
    CALLGRIND_TOGGLE_COLLECT;
    CALLGRIND_DUMP_STATS_AT(triggers.back().c_str());
  }

  dvr::JsonWriter j;
  j.begin_object();
  write_build(j);
  char crc[9];
  std::snprintf(crc, sizeof crc, "%08x", s->model().metadata_crc32());
  j.key("model_metadata_crc32").value(crc);
  j.key("config").value(s->model().get_string("diffvla_pp.config"));
  j.key("host_cpu").value(dvr::cpu_model_name());
  j.key("level").value(dvr::level_name(s->plan().options().level));
  j.key("profile").value(dvr::profile_name(s->plan().options().profile));
  j.key("threads").value(s->threads());
  j.key("nodes").value(static_cast<int64_t>(n));
  j.key("runs").begin_array();
  for (size_t k = 0; k < runs.size(); ++k) {
    j.begin_object().key("stage").value(runs[k].stage).key("trigger").value(triggers[k]);
    j.key("begin")
        .value(static_cast<int64_t>(runs[k].begin))
        .key("end")
        .value(static_cast<int64_t>(runs[k].end));
    j.end_object();
  }
  j.end_array();
  j.end_object();
  std::printf("%s\n", j.str().c_str());
  return 0;
#endif
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "count_stages: %s\n", e.what());
    return 1;
  }
}
