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

cv::Mat decode_u8_image(const pb::Image& image, const std::string& field, int width, int height) {
  cv::Mat out;
  if (image.format() == pb::Image::FORMAT_PNG) {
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
