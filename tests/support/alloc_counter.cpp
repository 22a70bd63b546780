#include "tests/support/alloc_counter.h"

#include <atomic>
#include <cstddef>

// AddressSanitizer owns malloc and friends (its interceptors must see every allocation, and
// replacing them again here crashes before main). Under it the counter uses the sanitizer's
// allocation hook, which its allocator calls for every malloc, calloc, realloc, memalign,
// aligned_alloc, posix_memalign and operator new: the same calls the glibc forwarders below count.
#if defined(__SANITIZE_ADDRESS__)
#define DVR_ALLOC_COUNTER_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define DVR_ALLOC_COUNTER_ASAN 1
#endif
#endif

#ifdef DVR_ALLOC_COUNTER_ASAN
#if __has_include(<sanitizer/allocator_interface.h>)
#include <sanitizer/allocator_interface.h>
#else
// g++ installs the sanitizer runtime without its headers; this is the runtime's declaration.
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*, size_t),
                                                         void (*free_hook)(const volatile void*));
#endif
#endif

namespace {
std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};
inline void count() {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
}

#ifdef DVR_ALLOC_COUNTER_ASAN
void on_malloc(const volatile void*, size_t) { count(); }
void on_free(const volatile void*) {}
// Installed once, before the first count; the sanitizer keeps a handful of hook slots.
void install_hooks() {
  static const bool installed = __sanitizer_install_malloc_and_free_hooks(on_malloc, on_free) != 0;
  (void)installed;
}
#else
void install_hooks() {}
#endif
}  // namespace

namespace dvr::test {
void start_counting_allocations() {
  install_hooks();
  g_allocations = 0;
  g_counting = true;
}
long stop_counting_allocations() {
  g_counting = false;
  return g_allocations.load();
}
}  // namespace dvr::test

#ifndef DVR_ALLOC_COUNTER_ASAN
extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void* __libc_memalign(size_t, size_t);
void __libc_free(void*);

void* malloc(size_t n) {
  count();
  return __libc_malloc(n);
}
void* calloc(size_t a, size_t b) {
  count();
  return __libc_calloc(a, b);
}
void* realloc(void* p, size_t n) {
  count();
  return __libc_realloc(p, n);
}
void* memalign(size_t a, size_t n) {
  count();
  return __libc_memalign(a, n);
}
void* aligned_alloc(size_t a, size_t n) {
  count();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, size_t a, size_t n) {
  count();
  *out = __libc_memalign(a, n);
  return *out ? 0 : 12;
}
void free(void* p) { __libc_free(p); }
}
#endif
