// Purpose: unit tests of the tiled 90 deg CCW rotation against its definition, every pixel size, with
// row padding, sizes that fill no block and sizes spanning several tiles.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <vector>

#include "rotate.hpp"

namespace {

std::vector<unsigned char> reference(const std::vector<unsigned char>& src, std::size_t stride, std::int64_t w,
                                     std::int64_t h, std::size_t bpp) {
  std::vector<unsigned char> out(static_cast<std::size_t>(w * h) * bpp);
  for (std::int64_t i = 0; i < w; ++i)
    for (std::int64_t j = 0; j < h; ++j)
      std::memcpy(&out[(static_cast<std::size_t>(i * h + j)) * bpp], &src[j * stride + (w - 1 - i) * bpp], bpp);
  return out;
}

}  // namespace

TEST(Rotate, MatchesTheDefinitionForEveryPixelSizeAndShape) {
  const std::pair<std::int64_t, std::int64_t> shapes[] = {{1, 1}, {4, 2}, {9, 8}, {37, 29}, {300, 270}, {8, 520}};
  for (std::size_t bpp : {1u, 2u, 3u}) {
    for (const auto& [w, h] : shapes) {
      for (std::size_t pad : {0u, 5u}) {
        const std::size_t stride = static_cast<std::size_t>(w) * bpp + pad;
        std::vector<unsigned char> src(stride * static_cast<std::size_t>(h));
        for (std::size_t k = 0; k < src.size(); ++k) src[k] = static_cast<unsigned char>(k * 31 + (k >> 8));
        std::vector<unsigned char> dst(static_cast<std::size_t>(w * h) * bpp, 0xEE);
        fgc::rotate_ccw(src.data(), stride, w, h, bpp, dst.data());
        EXPECT_EQ(dst, reference(src, stride, w, h, bpp)) << w << "x" << h << " bpp " << bpp << " pad " << pad;
      }
    }
  }
}

TEST(Rotate, TopRightCornerBecomesTopLeft) {
  const std::vector<unsigned char> src = {'A', 'B', 'C', 'D', 'E', 'F', 'G', 'H'};  // 4 x 2
  std::vector<unsigned char> dst(8);
  fgc::rotate_ccw(src.data(), 4, 4, 2, 1, dst.data());
  EXPECT_EQ(std::string(dst.begin(), dst.end()), "DHCGBFAE");
}

TEST(Rotate, RefusesAnotherPixelSizeOrAShortStride) {
  std::vector<unsigned char> buf(64);
  EXPECT_THROW(fgc::rotate_ccw(buf.data(), 16, 4, 2, 4, buf.data()), std::invalid_argument);
  EXPECT_THROW(fgc::rotate_ccw(buf.data(), 3, 4, 2, 1, buf.data()), std::invalid_argument);
}
