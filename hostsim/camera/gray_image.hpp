// 8-bit grayscale image of the simulated camera, row-major, `stride` bytes per row.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace ilvs::sim {

struct GrayImage {
  int width = 0;
  int height = 0;
  int stride = 0;  // bytes per row, >= width
  std::vector<std::uint8_t> data;

  GrayImage() = default;
  GrayImage(int width_px, int height_px, std::uint8_t fill = 0) { resize(width_px, height_px, fill); }

  // Reallocates only when the size changes; every pixel is set to `fill`.
  void resize(int width_px, int height_px, std::uint8_t fill = 0);
  bool empty() const { return width <= 0 || height <= 0 || data.empty(); }

  std::uint8_t* row(int y) { return data.data() + static_cast<std::size_t>(y) * stride; }
  const std::uint8_t* row(int y) const { return data.data() + static_cast<std::size_t>(y) * stride; }
  std::uint8_t at(int x, int y) const { return row(y)[x]; }
  std::uint8_t& at(int x, int y) { return row(y)[x]; }
};

// Binary PGM (P5). Throws std::runtime_error if the file cannot be written.
void writePgm(const GrayImage& image, const std::string& path);
// Reads a binary PGM (P5, maxval 255) written by writePgm or another tool. Throws std::runtime_error.
GrayImage readPgm(const std::string& path);

}  // namespace ilvs::sim
