// Purpose: the tiled 90 deg CCW rotation (see rotate.hpp). Blocks of pixels are transposed in registers
// (8x8 bytes, 4x4 16-bit words in 64-bit words) and written as whole 8-byte runs, tile by tile, so the
// source rows a tile reads and the destination rows it writes stay in cache; a plain column walk would
// miss on every pixel. RGB8 moves 3-byte items through the same tiles. The edges that do not fill a
// block go pixel by pixel.
#include "rotate.hpp"

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>

namespace fgc {
namespace {

// a tile: 64 source columns (64 destination rows) by 256 source rows; 2448x2048 Mono8 ~4 ms of CPU,
// within the noise of 16-64 x 64-256 on the machine it was measured on (docs/performance.md)
constexpr std::int64_t kTileC = 64, kTileJ = 256;

struct Geometry {
  const unsigned char* src;
  std::size_t stride;  // source bytes a row
  std::int64_t width, height;
  unsigned char* dst;  // width rows of height pixels
};

// x[r] holds row r of an 8x8 byte block (byte k = column k, little-endian order); afterwards x[k]
// holds column k. Swaps 4x4, then 2x2, then 1x1 sub-blocks.
inline void transpose8x8(std::uint64_t x[8]) {
  for (int r = 0; r < 4; ++r) {
    const std::uint64_t a = x[r], b = x[r + 4];
    x[r] = (a & 0x00000000FFFFFFFFULL) | (b << 32);
    x[r + 4] = (a >> 32) | (b & 0xFFFFFFFF00000000ULL);
  }
  for (int r : {0, 1, 4, 5}) {
    const std::uint64_t a = x[r], b = x[r + 2];
    x[r] = (a & 0x0000FFFF0000FFFFULL) | ((b & 0x0000FFFF0000FFFFULL) << 16);
    x[r + 2] = ((a >> 16) & 0x0000FFFF0000FFFFULL) | (b & 0xFFFF0000FFFF0000ULL);
  }
  for (int r : {0, 2, 4, 6}) {
    const std::uint64_t a = x[r], b = x[r + 1];
    x[r] = (a & 0x00FF00FF00FF00FFULL) | ((b & 0x00FF00FF00FF00FFULL) << 8);
    x[r + 1] = ((a >> 8) & 0x00FF00FF00FF00FFULL) | (b & 0xFF00FF00FF00FF00ULL);
  }
}

// The same for a 4x4 block of 16-bit words.
inline void transpose4x4(std::uint64_t x[4]) {
  for (int r = 0; r < 2; ++r) {
    const std::uint64_t a = x[r], b = x[r + 2];
    x[r] = (a & 0x00000000FFFFFFFFULL) | (b << 32);
    x[r + 2] = (a >> 32) | (b & 0xFFFFFFFF00000000ULL);
  }
  for (int r : {0, 2}) {
    const std::uint64_t a = x[r], b = x[r + 1];
    x[r] = (a & 0x0000FFFF0000FFFFULL) | ((b & 0x0000FFFF0000FFFFULL) << 16);
    x[r + 1] = ((a >> 16) & 0x0000FFFF0000FFFFULL) | (b & 0xFFFF0000FFFF0000ULL);
  }
}

// One pixel: source (row j, column c) -> destination (row width-1-c, column j).
template <std::size_t Bpp>
inline void move_pixel(const Geometry& g, std::int64_t j, std::int64_t c) {
  std::memcpy(g.dst + static_cast<std::size_t>(g.width - 1 - c) * static_cast<std::size_t>(g.height) * Bpp +
                  static_cast<std::size_t>(j) * Bpp,
              g.src + static_cast<std::size_t>(j) * g.stride + static_cast<std::size_t>(c) * Bpp, Bpp);
}

// One block of N x N pixels (N * Bpp == 8 bytes a row) at source row j, column c.
template <std::size_t Bpp>
inline void move_block(const Geometry& g, std::int64_t j, std::int64_t c) {
  constexpr int kN = 8 / Bpp;
  std::uint64_t x[kN];
  for (int r = 0; r < kN; ++r)
    std::memcpy(&x[r], g.src + static_cast<std::size_t>(j + r) * g.stride + static_cast<std::size_t>(c) * Bpp, 8);
  if constexpr (Bpp == 1) {
    transpose8x8(x);
  } else {
    transpose4x4(x);
  }
  const std::size_t row = static_cast<std::size_t>(g.height) * Bpp;
  for (int k = 0; k < kN; ++k)
    std::memcpy(g.dst + static_cast<std::size_t>(g.width - 1 - c - k) * row + static_cast<std::size_t>(j) * Bpp, &x[k],
                8);
}

template <std::size_t Bpp>
void rotate_tiled(const Geometry& g) {
  // Bpp 3 has no register block: every pixel of a tile moves alone (as one 3-byte item)
  constexpr std::int64_t kN = Bpp == 3 ? 1 : static_cast<std::int64_t>(8 / Bpp);
  const std::int64_t w_blocks = g.width / kN * kN, h_blocks = g.height / kN * kN;
  for (std::int64_t c0 = 0; c0 < w_blocks; c0 += kTileC) {
    const std::int64_t c1 = std::min(w_blocks, c0 + kTileC);
    for (std::int64_t j0 = 0; j0 < h_blocks; j0 += kTileJ) {
      const std::int64_t j1 = std::min(h_blocks, j0 + kTileJ);
      for (std::int64_t c = c0; c < c1; c += kN) {
        for (std::int64_t j = j0; j < j1; j += kN) {
          if constexpr (Bpp == 3) {
            move_pixel<Bpp>(g, j, c);
          } else {
            move_block<Bpp>(g, j, c);
          }
        }
      }
    }
  }
  // the edges no block covers: the last columns (all rows), the last rows (the other columns)
  for (std::int64_t j = 0; j < g.height; ++j)
    for (std::int64_t c = w_blocks; c < g.width; ++c) move_pixel<Bpp>(g, j, c);
  for (std::int64_t j = h_blocks; j < g.height; ++j)
    for (std::int64_t c = 0; c < w_blocks; ++c) move_pixel<Bpp>(g, j, c);
}

}  // namespace

void rotate_ccw(const unsigned char* src, std::size_t stride, std::int64_t width, std::int64_t height, std::size_t bpp,
                unsigned char* dst) {
  if (width < 0 || height < 0 || stride < static_cast<std::size_t>(width) * bpp)
    throw std::invalid_argument("rotate_ccw: stride shorter than a row");
  const Geometry g{src, stride, width, height, dst};
  switch (bpp) {
    case 1: rotate_tiled<1>(g); return;
    case 2: rotate_tiled<2>(g); return;
    case 3: rotate_tiled<3>(g); return;
    default: throw std::invalid_argument("rotate_ccw: " + std::to_string(bpp) + " bytes a pixel");
  }
}

}  // namespace fgc
