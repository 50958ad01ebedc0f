#include "gray_image.hpp"

#include <fstream>
#include <stdexcept>

namespace ilvs::sim {

void GrayImage::resize(int width_px, int height_px, std::uint8_t fill) {
  if (width_px < 0 || height_px < 0) throw std::invalid_argument("GrayImage: negative size");
  width = width_px;
  height = height_px;
  stride = width_px;
  data.assign(static_cast<std::size_t>(stride) * height, fill);
}

void writePgm(const GrayImage& image, const std::string& path) {
  if (image.stride < image.width || image.data.size() < static_cast<std::size_t>(image.stride) * image.height)
    throw std::invalid_argument("writePgm: malformed image");
  std::ofstream out(path, std::ios::binary);
  if (!out) throw std::runtime_error("writePgm: cannot open '" + path + "' for writing");
  out << "P5\n" << image.width << ' ' << image.height << "\n255\n";
  for (int y = 0; y < image.height; ++y)
    out.write(reinterpret_cast<const char*>(image.row(y)), image.width);
  if (!out) throw std::runtime_error("writePgm: write to '" + path + "' failed");
}

GrayImage readPgm(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("readPgm: cannot open '" + path + "'");
  std::string magic;
  int width = 0, height = 0, maxval = 0;
  in >> magic >> width >> height >> maxval;
  if (!in || magic != "P5" || width <= 0 || height <= 0 || maxval != 255)
    throw std::runtime_error("readPgm: '" + path + "' is not an 8-bit binary PGM");
  in.get();  // the single whitespace after maxval
  GrayImage image(width, height);
  in.read(reinterpret_cast<char*>(image.data.data()), static_cast<std::streamsize>(image.data.size()));
  if (!in) throw std::runtime_error("readPgm: '" + path + "' is truncated");
  return image;
}

}  // namespace ilvs::sim
