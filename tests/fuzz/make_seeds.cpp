// Writes generated seeds for the fuzz targets (make_seeds.sh calls it):
//   models DIR  fuzz_model_file: a few small model files written with ModelWriter (every metadata
//               kind, every dtype, a packed layout), each also truncated at the places the reader
//               checks (the header, the metadata, the tensor directory, the data), and variants
//               with a tensor byte flipped so that the checksum fails
//   images DIR  fuzz_scene: small PNG and JPEG camera images and masks, each behind the target's
//               mode byte and the expected width and height
// The output is deterministic, so the same format and encoders give the same corpus.
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "weights/model_file.h"

namespace {

std::vector<unsigned char> read_all(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<unsigned char>(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void write_all(const std::string& path, const std::vector<unsigned char>& bytes, size_t n) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(n));
  if (!out) throw dvr::Error("cannot write " + path);
}

std::vector<unsigned char> iota_bytes(size_t n, unsigned char start) {
  std::vector<unsigned char> b(n);
  for (size_t i = 0; i < n; ++i) b[i] = static_cast<unsigned char>(start + 7 * i);
  return b;
}

// The seed and its truncations; `flip` (when non-zero) is an offset from the end whose byte is
// flipped in one more variant.
void emit(const std::string& dir, const std::string& name, const dvr::ModelWriter& w, size_t flip) {
  const std::string path = dir + "/" + name + ".dvr";
  w.write(path);
  const std::vector<unsigned char> bytes = read_all(path);
  const size_t n = bytes.size();
  for (const size_t cut : {size_t{8}, size_t{24}, n / 4, n / 2, n - 65, n - 1}) {
    if (cut > 0 && cut < n) write_all(dir + "/" + name + "-cut" + std::to_string(cut) + ".dvr", bytes, cut);
  }
  if (flip > 0 && flip <= n) {
    std::vector<unsigned char> bad = bytes;
    bad[n - flip] ^= 0x5a;
    write_all(dir + "/" + name + "-badcrc.dvr", bad, n);
  }
}

void write_models(const std::string& dir) {
    emit(dir, "empty", dvr::ModelWriter(), 0);

    dvr::ModelWriter meta;
    meta.set_u32("seed.u32", 64);
    meta.set_i64("seed.i64", -3);
    meta.set_f32("seed.f32", 0.25f);
    meta.set_f64("seed.f64", -1.5);
    meta.set_bool("seed.bool", true);
    meta.set_string("seed.string", "CAM_F0");
    meta.set_i64_array("seed.i64_array", {1, -2, 3});
    meta.set_f32_array("seed.f32_array", {0.5f, -0.5f});
    meta.set_string_array("seed.string_array", {"CAM_F0", "CAM_B0", ""});
    const std::vector<float> w = {1, 2, 3, 4, 5, 6};
    meta.add_tensor("mlp.0.weight", dvr::DType::f32, {2, 3}, w.data(), w.size() * sizeof(float));
    emit(dir, "meta", meta, 64);

    dvr::ModelWriter tensors;
    tensors.set_string("seed.kind", "tensors");
    const std::vector<float> scalar = {3.5f};
    tensors.add_tensor("t.scalar", dvr::DType::f32, {}, scalar.data(), sizeof(float));
    tensors.add_tensor("t.f16", dvr::DType::f16, {4}, iota_bytes(8, 1));
    tensors.add_tensor("t.i8", dvr::DType::i8, {3, 1}, iota_bytes(3, 2));
    tensors.add_tensor("t.i32", dvr::DType::i32, {2}, iota_bytes(8, 3));
    tensors.add_tensor("t.u8", dvr::DType::u8, {5}, iota_bytes(5, 4));
    tensors.add_tensor("t.packed", dvr::DType::f32, {1, 16}, iota_bytes(64, 5), "gemm_f32_nr16");
    emit(dir, "tensors", tensors, 64);
}

// fuzz_scene's image input: mode byte, width, height, then the encoded file.
void write_image(const std::string& path, uint8_t mode, const cv::Mat& img, const char* ext) {
  std::vector<unsigned char> file;
  if (!cv::imencode(ext, img, file)) throw dvr::Error(std::string("cannot encode ") + ext);
  std::vector<unsigned char> seed = {mode, static_cast<unsigned char>(img.cols), static_cast<unsigned char>(img.rows)};
  seed.insert(seed.end(), file.begin(), file.end());
  write_all(path, seed, seed.size());
}

void write_images(const std::string& dir) {
  const int w = 16, h = 8;
  cv::Mat camera(h, w, CV_8UC3), mask(h, w, CV_8UC1);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      camera.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>(16 * x), static_cast<uint8_t>(32 * y),
                                             static_cast<uint8_t>(8 * (x + y)));
      mask.at<uint8_t>(y, x) = (x + y) % 3 == 0 ? 1 : 0;
    }
  }
  write_image(dir + "/camera.png", 3, camera, ".png");
  write_image(dir + "/camera.jpg", 4, camera, ".jpg");
  write_image(dir + "/mask.png", 5, mask, ".png");
  write_image(dir + "/mask.jpg", 6, mask, ".jpg");
  write_image(dir + "/camera-gray.png", 3, mask, ".png");
}

}  // namespace

int main(int argc, char** argv) {
  const std::string what = argc == 3 ? argv[1] : "";
  if (what != "models" && what != "images") {
    std::fprintf(stderr, "usage: dvr_fuzz_make_seeds models|images OUT_DIR\n");
    return 2;
  }
  try {
    if (what == "models") write_models(argv[2]);
    else write_images(argv[2]);
  } catch (const dvr::Error& e) {
    std::fprintf(stderr, "dvr_fuzz_make_seeds: %s\n", e.what());
    return 1;
  }
  return 0;
}
