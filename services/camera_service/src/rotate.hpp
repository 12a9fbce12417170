// Purpose: the 90 deg counter-clockwise rotation of a frame (the rig's stored orientation), done once
// where the pixels are copied into the spool anyway: a tiled transpose instead of a plain copy.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fgc {

// dst[i][j] = src[j][width-1-i]: `width` rows of `height` pixels, no padding; src has `height` rows of
// `width` pixels, `stride` bytes apart (>= width * bpp: Aravis' row padding is skipped here). bpp is
// 1, 2 or 3 (Mono8/Bayer, Mono16, RGB8); a pixel moves as one item, its bytes in order (Mono16 stays
// little-endian). Throws std::invalid_argument for another bpp or a short stride.
void rotate_ccw(const unsigned char* src, std::size_t stride, std::int64_t width, std::int64_t height, std::size_t bpp,
                unsigned char* dst);

}  // namespace fgc
