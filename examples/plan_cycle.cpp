// plan_cycle (C++17): the same cycle as plan_cycle.c, with the same output, through the C++
// wrapper (diffvla.hpp).
//
// Opens the model file given on the command line, compiles it (exact profile, two threads), binds
// a fixed byte pattern to every camera input and fixed values to ego_status, runs one cycle and
// prints the result with every float as the hex bits of its IEEE value. Exit status: 0 when the
// cycle produced a plan, 1 otherwise. Built by examples/CMakeLists.txt (find_package(diffvla)).
#include <array>
#include <cinttypes>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <diffvla/diffvla.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

// For t, t - 1, t - 2 and t - 3: the driving command one-hot (left, straight, right, unknown), vx,
// vy (m/s) and ax, ay (m/s^2) (docs/SCENE_FORMAT.md): the values of plan_cycle.c.
const std::array<float, 32> kEgoStatus = {0.0f, 1.0f, 0.0f, 0.0f, 6.5f,   0.125f,  0.25f, -0.0625f,
                                          0.0f, 1.0f, 0.0f, 0.0f, 6.375f, 0.125f,  0.25f, -0.0625f,
                                          0.0f, 1.0f, 0.0f, 0.0f, 6.25f,  0.0625f, 0.5f,  0.0f,
                                          0.0f, 1.0f, 0.0f, 0.0f, 6.0f,   0.0f,    0.5f,  0.0f};

uint32_t bits_of(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
}

int run(const char* path) {
  dvr::api::Planner planner;
  planner.open(path);
  dvr_options options = dvr::api::default_options();
  options.threads = 2;
  planner.compile(options);

  std::vector<std::vector<uint8_t>> pixels;  // caller-owned: must outlive the cycle
  const size_t n_inputs = planner.input_count();
  for (size_t i = 0; i < n_inputs; ++i) {
    dvr_tensor_info info;
    planner.input(i, &info);
    const std::string name = info.name;
    if (name.rfind("image.", 0) == 0) {
      // u8 [height, width, 3]: pixel (x, y), channel c of camera k is (x*7 + y*13 + c*29 + k*3).
      if (info.rank != 3 || info.shape[2] != 3)
        throw std::runtime_error("input " + name + " is not a [height, width, 3] image");
      const int64_t h = info.shape[0], w = info.shape[1];
      const int64_t k = static_cast<int64_t>(pixels.size());
      std::vector<uint8_t>& img = pixels.emplace_back(static_cast<size_t>(h * w * 3));
      for (int64_t y = 0; y < h; ++y)
        for (int64_t x = 0; x < w; ++x)
          for (int64_t c = 0; c < 3; ++c)
            img[static_cast<size_t>((y * w + x) * 3 + c)] =
                static_cast<uint8_t>((x * 7 + y * 13 + c * 29 + k * 3) & 255);
      planner.bind_image(info.name, dvr::api::rgb_image(img.data(), static_cast<int32_t>(w),
                                                        static_cast<int32_t>(h)));
    } else if (name == "ego_status") {
      planner.bind_input(info.name, kEgoStatus.data(), sizeof kEgoStatus);
    } else {
      throw std::runtime_error("the plan has an input '" + name +
                               "' this example does not provide");
    }
  }

  planner.run_cycle(0.0);
  dvr_result result;
  dvr_result_init(&result);
  planner.read_result(&result);

  std::printf("status %s\n", dvr_cycle_status_name(result.status));
  std::printf("source %d\n", static_cast<int>(result.source));
  std::printf("chosen_index %d\n", static_cast<int>(result.chosen_index));
  std::printf("score %08" PRIx32 "\n", bits_of(result.chosen_score));
  for (int p = 0; p < result.n_poses; ++p)
    std::printf("pose %d %08" PRIx32 " %08" PRIx32 " %08" PRIx32 "\n", p,
                bits_of(result.trajectory[p][0]), bits_of(result.trajectory[p][1]),
                bits_of(result.trajectory[p][2]));
  return result.status == DVR_CYCLE_OK ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: plan_cycle MODEL.dvr\n");
    return 2;
  }
  try {
    return run(argv[1]);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "plan_cycle: %s\n", e.what());
    return 1;
  }
}
