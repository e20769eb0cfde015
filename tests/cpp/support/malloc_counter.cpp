#include "support/malloc_counter.hpp"

#include <atomic>
#include <cstdlib>

// glibc's own entry points: the definitions below interpose the malloc family for the whole test
// executable (operator new, Eigen's aligned_malloc and KDL all end up here), count, and forward.
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
}

namespace {
std::atomic<std::size_t> g_mallocs{0};
inline void count() noexcept { g_mallocs.fetch_add(1, std::memory_order_relaxed); }
}  // namespace

namespace rgc::test {
std::size_t malloc_count() noexcept { return g_mallocs.load(std::memory_order_relaxed); }
}  // namespace rgc::test

extern "C" {
void* malloc(std::size_t n) {
  count();
  return __libc_malloc(n);
}
void* calloc(std::size_t a, std::size_t b) {
  count();
  return __libc_calloc(a, b);
}
void* realloc(void* p, std::size_t n) {
  count();
  return __libc_realloc(p, n);
}
void* memalign(std::size_t alignment, std::size_t n) {
  count();
  return __libc_memalign(alignment, n);
}
void* aligned_alloc(std::size_t alignment, std::size_t n) {
  count();
  return __libc_memalign(alignment, n);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t n) {
  count();
  void* p = __libc_memalign(alignment, n);
  if (p == nullptr) return 12;  // ENOMEM
  *out = p;
  return 0;
}
}
