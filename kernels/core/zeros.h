#pragma once
// One 64-byte aligned block of +0.0f that kernels point at in place of a row that is not there
// (im2col taps in the padding, keys past the end of a sequence, sample corners outside a map), so
// that the copy or the accumulation needs no branch. A constant: its value and address are the
// same in every translation unit, whatever ISA flags the unit is built with.
#include <cstdint>

namespace dvr {

constexpr int64_t kZeroFloats = 2048;
alignas(64) inline constexpr float kZeros[kZeroFloats] = {};

}  // namespace dvr
