/* Co-tenant loads for bench/cotenant.py, one kind per process:
 *   load omp T      a process with T OpenMP threads that run short parallel regions with barriers
 *                   back to back (libgomp's threads spin between them, as another runtime's would)
 *   load stream MB  a memory streamer: a triad over three arrays of MB MiB each, forever
 *   load spin       a plain busy loop
 * Each runs until it is killed. */
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int main(int argc, char** argv) {
  if (argc < 2) return 2;
  if (strcmp(argv[1], "omp") == 0) {
    const int t = argc > 2 ? atoi(argv[2]) : 2;
    volatile double sink = 0;
    for (;;) {
#pragma omp parallel num_threads(t)
      {
        double x = omp_get_thread_num();
        for (int i = 0; i < 20000; ++i) x = x * 1.0000001 + 1e-9;
#pragma omp barrier
        if (x < 0) sink = x;
      }
    }
  }
  if (strcmp(argv[1], "stream") == 0) {
    const size_t n = (size_t)(argc > 2 ? atoi(argv[2]) : 64) << 18; /* floats in MB MiB */
    float* a = malloc(n * 4);
    float* b = malloc(n * 4);
    float* c = malloc(n * 4);
    if (!a || !b || !c) return 1;
    for (size_t i = 0; i < n; ++i) b[i] = c[i] = 1.0f;
    for (;;)
      for (size_t i = 0; i < n; ++i) a[i] = b[i] + 0.5f * c[i];
  }
  if (strcmp(argv[1], "spin") == 0) {
    volatile unsigned long x = 0;
    for (;;) ++x;
  }
  return 2;
}
