/// @file alloc_counter.h
/// Test-only allocation counter: replaces global operator new and (glibc, not under
/// sanitizers, which own malloc) malloc itself, because Eigen allocates its temporaries with
/// std::malloc. Include in exactly one translation unit of a test binary.
/// Use: g_allocations = 0; g_count_allocations = true; ...; g_count_allocations = false.
#pragma once
// Include after all system and Eigen headers (it redeclares malloc, posix_memalign).

#include <atomic>
#include <cstdlib>
#include <new>

// ---------------------------------------------------------------------------------------
// Allocation counter: global operator new, and (glibc, not under sanitizers, which own
// malloc) malloc itself, because Eigen allocates its temporaries with std::malloc.
// ---------------------------------------------------------------------------------------
namespace {
std::atomic<bool> g_count_allocations{false};
std::atomic<long> g_allocations{0};
// When set, only allocations on a thread that called countThisThread() count.
std::atomic<bool> g_count_only_marked_threads{false};
thread_local bool t_marked = false;
inline void noteAllocation() {
  if (g_count_allocations.load(std::memory_order_relaxed) &&
      (!g_count_only_marked_threads.load(std::memory_order_relaxed) || t_marked))
    ++g_allocations;
}
/// Count only this thread's allocations from now on (e.g. the query thread, not a worker).
inline void countThisThread() {
  t_marked = true;
  g_count_only_marked_threads = true;
}
}  // namespace

// new is served by malloc and delete by free on purpose (one counter for both).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpragmas"
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void* operator new(std::size_t size) {
  noteAllocation();
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) {
  noteAllocation();
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
#pragma GCC diagnostic pop

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define NPE_COUNT_MALLOC 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || \
    __has_feature(memory_sanitizer)
#define NPE_COUNT_MALLOC 0
#endif
#endif
#if !defined(NPE_COUNT_MALLOC) && defined(__GLIBC__)
#define NPE_COUNT_MALLOC 1
#endif
#ifndef NPE_COUNT_MALLOC
#define NPE_COUNT_MALLOC 0
#endif

#if NPE_COUNT_MALLOC
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void* malloc(std::size_t size) {
  noteAllocation();
  return __libc_malloc(size);
}
void* calloc(std::size_t n, std::size_t size) {
  noteAllocation();
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t size) {
  noteAllocation();
  return __libc_realloc(p, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) {
  noteAllocation();
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t size) {
  noteAllocation();
  *out = __libc_memalign(alignment, size);
  return *out != nullptr ? 0 : 12;  // ENOMEM
}
}
#endif
