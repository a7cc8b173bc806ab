#include "server/image_codec.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace a3d::server {

namespace pb = articulate3d::v1;

pb::Image to_image(const cv::Mat& mat, pb::Image::Format format) {
  pb::Image image;
  if (mat.empty()) return image;
  const cv::Mat continuous = mat.isContinuous() ? mat : mat.clone();
  image.set_width(continuous.cols);
  image.set_height(continuous.rows);
  image.set_channels(continuous.channels());
  image.set_format(format);
  image.set_data(reinterpret_cast<const char*>(continuous.data),
                 continuous.total() * continuous.elemSize());
  return image;
}

std::optional<std::pair<uint32_t, uint32_t>> png_size(const std::string& bytes) {
  // Signature, then the IHDR chunk (length 13, type, width, height big-endian), always first.
  static const char kSignature[] = "\x89PNG\r\n\x1a\n";
  if (bytes.size() < 24 || bytes.compare(0, 8, kSignature, 8) != 0 || bytes.compare(12, 4, "IHDR") != 0)
    return std::nullopt;
  auto be32 = [&](size_t at) {
    uint32_t v = 0;
    for (size_t i = 0; i < 4; ++i) v = (v << 8) | static_cast<unsigned char>(bytes[at + i]);
    return v;
  };
  return std::make_pair(be32(16), be32(20));
}

cv::Mat decode_u8_image(const pb::Image& image, const std::string& field, int width, int height) {
  cv::Mat out;
  if (image.format() == pb::Image::FORMAT_PNG) {
    // The size comes from the header, before anything is decoded: a 500 KB PNG can declare
    // 12000² pixels (1.1 GB decoded), and this runs on the RPC thread before admission.
    const auto size = png_size(image.data());
    if (!size) invalid_argument("{} is not a readable PNG (no PNG signature and IHDR header)", field);
    const auto [w, h] = *size;
    if ((width > 0 && w != static_cast<uint32_t>(width)) || (height > 0 && h != static_cast<uint32_t>(height)))
      invalid_argument("{} is {}x{} (PNG header), the views are {}x{}", field, w, h, width, height);
    if (w == 0 || h == 0 || w > kMaxDecodedSide || h > kMaxDecodedSide)
      invalid_argument("{} is {}x{} (PNG header), outside [1, {}] per side", field, w, h, kMaxDecodedSide);
    const cv::Mat bytes(1, static_cast<int>(image.data().size()), CV_8UC1,
                        const_cast<char*>(image.data().data()));
    cv::Mat decoded = image.data().empty() ? cv::Mat() : cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
    if (decoded.empty()) invalid_argument("{} is not a readable PNG", field);
    if (decoded.depth() != CV_8U) invalid_argument("{} is not an 8-bit PNG", field);
    if (decoded.channels() == 3) cv::cvtColor(decoded, out, cv::COLOR_BGR2RGB);
    else if (decoded.channels() == 4) cv::cvtColor(decoded, out, cv::COLOR_BGRA2RGBA);
    else out = decoded;
  } else if (image.format() == pb::Image::FORMAT_U8) {
    const int c = image.channels();
    if (c != 1 && c != 3 && c != 4) invalid_argument("{} has {} channels (1, 3 or 4)", field, c);
    if (image.width() <= 0 || image.height() <= 0)
      invalid_argument("{} is {}x{}", field, image.width(), image.height());
    const size_t expected = static_cast<size_t>(image.width()) * image.height() * c;
    if (image.data().size() != expected)
      invalid_argument("{} has {} bytes, {}x{}x{} needs {}", field, image.data().size(),
                       image.width(), image.height(), c, expected);
    cv::Mat(image.height(), image.width(), CV_8UC(c), const_cast<char*>(image.data().data()))
        .copyTo(out);
  } else {
    invalid_argument("{}: format must be FORMAT_U8 or FORMAT_PNG", field);
  }
  if ((width > 0 && out.cols != width) || (height > 0 && out.rows != height))
    invalid_argument("{} is {}x{}, the views are {}x{}", field, out.cols, out.rows, width, height);
  return out;
}

}  // namespace a3d::server
