/* plan_cycle: one planning cycle through the C API on synthetic inputs.
 *
 * Opens the model file given on the command line, compiles it with the default options (exact
 * profile, two threads), binds a fixed byte pattern to every camera input and fixed values to
 * ego_status, runs one cycle and prints the result with every float as the hex bits of its IEEE
 * value, so that two builds (another compiler, another architecture) can be compared byte for
 * byte. Exit status: 0 when the cycle produced a plan, 1 otherwise.
 *
 *   cc plan_cycle.c $(pkg-config --cflags --libs diffvla) -o plan_cycle
 *   ./plan_cycle model.dvr
 */
#include <diffvla/diffvla.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_CAMERAS 16

/* For t, t - 1, t - 2 and t - 3: the driving command one-hot (left, straight, right, unknown), vx,
 * vy (m/s) and ax, ay (m/s^2) (docs/SCENE_FORMAT.md): straight ahead at about 6.5 m/s. */
static const float kEgoStatus[32] = {0.0f, 1.0f, 0.0f, 0.0f, 6.5f,   0.125f,  0.25f, -0.0625f,
                                     0.0f, 1.0f, 0.0f, 0.0f, 6.375f, 0.125f,  0.25f, -0.0625f,
                                     0.0f, 1.0f, 0.0f, 0.0f, 6.25f,  0.0625f, 0.5f,  0.0f,
                                     0.0f, 1.0f, 0.0f, 0.0f, 6.0f,   0.0f,    0.5f,  0.0f};

static uint32_t bits_of(float f) {
  uint32_t u;
  memcpy(&u, &f, sizeof u);
  return u;
}

static int fail(const char* what, dvr_status s) {
  fprintf(stderr, "plan_cycle: %s failed: %s: %s\n", what, dvr_status_name(s), dvr_last_error());
  return 1;
}

int main(int argc, char** argv) {
  dvr_planner* planner = NULL;
  dvr_options options;
  dvr_result result;
  uint8_t* pixels[MAX_CAMERAS];
  size_t n_inputs = 0, i;
  int n_cameras = 0, c, p, exit_code = 1;
  dvr_status s;

  if (argc != 2) {
    fprintf(stderr, "usage: plan_cycle MODEL.dvr\n");
    return 2;
  }
  s = dvr_open_file(argv[1], 1, DVR_API_VERSION, &planner);
  if (s != DVR_OK) return fail("dvr_open_file", s);

  dvr_options_init(&options);
  options.threads = 2;
  s = dvr_compile(planner, &options);
  if (s != DVR_OK) {
    exit_code = fail("dvr_compile", s);
    goto done;
  }

  s = dvr_tensor_count(planner, 0, &n_inputs);
  if (s != DVR_OK) {
    exit_code = fail("dvr_tensor_count", s);
    goto done;
  }
  for (i = 0; i < n_inputs; ++i) {
    dvr_tensor_info info;
    dvr_tensor_info_init(&info);
    s = dvr_tensor_at(planner, 0, i, &info);
    if (s != DVR_OK) {
      exit_code = fail("dvr_tensor_at", s);
      goto done;
    }
    if (strncmp(info.name, "image.", 6) == 0) {
      /* u8 [height, width, 3]: pixel (x, y), channel c of camera k is (x*7 + y*13 + c*29 + k*3). */
      dvr_image image;
      int64_t x, y, h, w;
      if (info.rank != 3 || info.shape[2] != 3 || n_cameras == MAX_CAMERAS) {
        fprintf(stderr, "plan_cycle: input %s is not a [height, width, 3] image\n", info.name);
        goto done;
      }
      h = info.shape[0];
      w = info.shape[1];
      pixels[n_cameras] = (uint8_t*)malloc((size_t)(h * w * 3));
      if (!pixels[n_cameras]) {
        fprintf(stderr, "plan_cycle: out of memory\n");
        goto done;
      }
      for (y = 0; y < h; ++y)
        for (x = 0; x < w; ++x)
          for (c = 0; c < 3; ++c)
            pixels[n_cameras][(y * w + x) * 3 + c] =
                (uint8_t)((x * 7 + y * 13 + c * 29 + n_cameras * 3) & 255);
      dvr_image_init(&image);
      image.format = DVR_PIXEL_RGB;
      image.width = (int32_t)w;
      image.height = (int32_t)h;
      image.data = pixels[n_cameras];
      ++n_cameras;
      s = dvr_bind_image(planner, info.name, &image);
      if (s != DVR_OK) {
        exit_code = fail("dvr_bind_image", s);
        goto done;
      }
    } else if (strcmp(info.name, "ego_status") == 0) {
      s = dvr_bind_input(planner, info.name, kEgoStatus, sizeof kEgoStatus);
      if (s != DVR_OK) {
        exit_code = fail("dvr_bind_input", s);
        goto done;
      }
    } else {
      fprintf(stderr, "plan_cycle: the plan has an input '%s' this example does not provide\n",
              info.name);
      goto done;
    }
  }

  s = dvr_run_cycle(planner, 0.0, NULL);
  if (s != DVR_OK) {
    exit_code = fail("dvr_run_cycle", s);
    goto done;
  }
  dvr_result_init(&result);
  s = dvr_read_result(planner, &result);
  if (s != DVR_OK) {
    exit_code = fail("dvr_read_result", s);
    goto done;
  }

  printf("status %s\n", dvr_cycle_status_name(result.status));
  printf("source %d\n", (int)result.source);
  printf("chosen_index %d\n", (int)result.chosen_index);
  printf("score %08x\n", (unsigned)bits_of(result.chosen_score));
  for (p = 0; p < result.n_poses; ++p)
    printf("pose %d %08x %08x %08x\n", p, (unsigned)bits_of(result.trajectory[p][0]),
           (unsigned)bits_of(result.trajectory[p][1]), (unsigned)bits_of(result.trajectory[p][2]));
  exit_code = result.status == DVR_CYCLE_OK ? 0 : 1;

done:
  dvr_close(planner);
  for (c = 0; c < n_cameras; ++c) free(pixels[c]);
  return exit_code;
}
