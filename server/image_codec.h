// Conversions between the API's Image message and OpenCV matrices, with the checks that turn a
// malformed client image into an INVALID_ARGUMENT naming the field.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <utility>

#include <opencv2/core.hpp>

#include "articulate3d/v1/articulate3d.pb.h"

namespace a3d::server {

// A matrix as an Image (raw interleaved rows; `format` says how to read the bytes).
articulate3d::v1::Image to_image(const cv::Mat& mat, articulate3d::v1::Image::Format format);

// An 8-bit client image (raw U8 with 1, 3 or 4 channels, or an encoded PNG) as RGB or RGBA
// (never BGR). Throws kInvalidArgument naming `field` when the bytes do not match the header or
// the image is not `width` × `height` (0 = any size).
// A PNG is checked against its IHDR header before it is decoded (and refused unless its sides are
// within kMaxDecodedSide, also when any size is accepted).
cv::Mat decode_u8_image(const articulate3d::v1::Image& image, const std::string& field,
                        int width = 0, int height = 0);

constexpr uint32_t kMaxDecodedSide = 8192;

// Width and height from a PNG's IHDR chunk; nullopt when `bytes` does not start like a PNG.
std::optional<std::pair<uint32_t, uint32_t>> png_size(const std::string& bytes);

}  // namespace a3d::server
