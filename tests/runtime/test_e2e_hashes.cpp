// Bit-exactness across machines: a tiny model's outputs on the golden scene must have the same
// FNV-1a 64 hashes on x86-64 (every level this CPU runs, forced scalar included), on aarch64 under
// qemu (scalar, NEON, dotprod, i8mm) and for 1 and 2 threads. The hashes are stored in
// tests/golden/e2e_tiny/runtime_hashes.txt (the E2E file) and tests/golden/vla_tiny/
// runtime_hashes.txt (both branches and the arbiter in one plan), one line per (vocabulary source,
// output); the model file itself is exported on the build host, so both architectures run the same
// bytes.
#include <gtest/gtest.h>

#include <algorithm>
#include <cinttypes>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include "kernels/core/cpu_features.h"
#include "runtime/scene.h"
#include "runtime/session.h"

namespace dvr {
namespace {

using Hashes = std::map<std::string, std::string>;  // output name -> hex digest

Hashes run_and_hash(const std::string& model, const Scene& scene, Level level, int threads) {
  auto s = Session::load(model);
  SessionOptions o;
  o.level = level;
  o.threads = threads;
  o.calibration = scene.calibration;
  s->compile(o);
  bind_scene(*s, scene);
  s->run();
  Hashes h;
  for (const std::string& name : s->output_names()) {
    const TensorRef r = s->output(name);
    char hex[17];
    std::snprintf(hex, sizeof hex, "%016" PRIx64, fnv1a64(r.data, r.nbytes()));
    h[name] = hex;
  }
  return h;
}

TEST(E2EHashes, OutputsMatchTheStoredHashesAtEveryLevelAndThreadCount) {
  const char* model = std::getenv("DVR_E2E_MODEL");
  const char* scene_dir = std::getenv("DVR_E2E_SCENE_DIR");
  const char* hash_file = std::getenv("DVR_E2E_HASHES");
  if (!model || !scene_dir || !hash_file) GTEST_SKIP() << "run through ctest (fixture exports the model)";

  OpenOptions peek;
  peek.verify_checksums = false;
  const std::string source = ModelFile::open(model, peek)->get_string("diffvla_pp.e2e.plan.vocab_source");
  const std::vector<std::string> cameras = model_cameras(*ModelFile::open(model, peek));
  const Scene scene = load_scene(scene_dir, cameras);

  const Hashes reference = run_and_hash(model, scene, Level::scalar, 1);
  for (int li = 0; li < kLevelCount; ++li) {
    const Level level = static_cast<Level>(li);
    if (!supports_level(host_cpu_features(), level)) continue;
    for (int threads : {1, 2}) {
      if (level == Level::scalar && threads == 1) continue;
      EXPECT_EQ(run_and_hash(model, scene, level, threads), reference)
          << "level " << level_name(level) << ", " << threads << " threads";
    }
  }

  Hashes stored;
  std::ifstream f(hash_file);
  ASSERT_TRUE(f) << "cannot open " << hash_file;
  std::string line;
  while (std::getline(f, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string src, name, hex;
    if (ls >> src >> name >> hex && src == source) stored[name] = hex;
  }
  std::string computed;
  for (const auto& kv : reference) computed += source + " " + kv.first + " " + kv.second + "\n";
  ASSERT_FALSE(stored.empty()) << hash_file << " has no hashes for vocabulary source '" << source
                               << "'; this machine computed:\n" << computed;
  EXPECT_EQ(stored, reference) << "this machine computed:\n" << computed;
}

}  // namespace
}  // namespace dvr
