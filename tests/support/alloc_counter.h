#pragma once
// Heap allocation counting for the zero-allocation tests: a test binary that links
// alloc_counter.cpp gets malloc, calloc, realloc, memalign, aligned_alloc and posix_memalign that
// forward to glibc and, between start() and stop(), count their calls. Under AddressSanitizer
// the same calls (and operator new) are counted through the sanitizer's allocation hook instead.
namespace dvr::test {

void start_counting_allocations();
// Stops counting; returns the number of allocations since start_counting_allocations().
long stop_counting_allocations();

}  // namespace dvr::test
