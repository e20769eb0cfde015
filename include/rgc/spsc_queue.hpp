#pragma once
/// \file spsc_queue.hpp
/// A lock-free single-producer / single-consumer ring buffer of fixed capacity for trivially
/// copyable elements: the real-time loop's events in and telemetry out (docs/realtime.md).
///
/// Exactly one thread may call `try_push` and exactly one (other) thread `try_pop`. Neither call
/// blocks, allocates, locks or throws. The storage is inside the object (allocate the owner once,
/// before the loop starts).
#include <array>
#include <atomic>
#include <cstddef>
#include <type_traits>

namespace rgc {

/// Fixed-capacity SPSC queue. \tparam Capacity a power of two >= 2; all Capacity slots are usable.
template <typename T, std::size_t Capacity>
class SpscQueue {
  static_assert(std::is_trivially_copyable<T>::value, "SpscQueue elements must be trivially copyable");
  static_assert(Capacity >= 2 && (Capacity & (Capacity - 1)) == 0, "SpscQueue capacity must be a power of two");

 public:
  /// Producer: append `value`; false (nothing written) if the queue is full.
  bool try_push(const T& value) noexcept {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    const std::size_t tail = tail_.load(std::memory_order_acquire);
    if (head - tail == Capacity) return false;
    buffer_[head & kMask] = value;
    head_.store(head + 1, std::memory_order_release);
    return true;
  }
  /// Consumer: take the oldest element into `out`; false (out untouched) if the queue is empty.
  bool try_pop(T& out) noexcept {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    const std::size_t head = head_.load(std::memory_order_acquire);
    if (head == tail) return false;
    out = buffer_[tail & kMask];
    tail_.store(tail + 1, std::memory_order_release);
    return true;
  }
  /// Number of elements; exact when called from the producer or the consumer with the other idle.
  std::size_t size_approx() const noexcept {
    return head_.load(std::memory_order_acquire) - tail_.load(std::memory_order_acquire);
  }
  bool empty() const noexcept { return size_approx() == 0; }
  static constexpr std::size_t capacity() noexcept { return Capacity; }

 private:
  static constexpr std::size_t kMask = Capacity - 1;
  // Monotonic counters (a 64-bit counter does not wrap in practice); separate cache lines so the
  // producer and the consumer do not share one.
  alignas(64) std::atomic<std::size_t> head_{0};  // next slot to write (producer)
  alignas(64) std::atomic<std::size_t> tail_{0};  // next slot to read (consumer)
  alignas(64) std::array<T, Capacity> buffer_{};
};

}  // namespace rgc
