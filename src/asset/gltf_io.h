// Loading a rigged glTF 2.0 asset (.glb or .gltf) into the plain model of model.h, with validation
// against explicit limits. Every problem with the input is an a3d::Error (kInvalidArgument, or
// kResourceExhausted for a limit) whose message names the file and the offending element; hostile
// input never crashes or aborts the process.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "asset/model.h"

namespace a3d::asset {

// Upper bounds on what one asset may contain. The defaults admit any reasonable game/DCC asset;
// a server tightens them to what it is willing to spend memory and time on.
struct LoadLimits {
  size_t max_bytes = size_t{256} << 20;       // the .glb / .gltf file (external buffers count too)
  size_t max_vertices = 2'000'000;            // of the merged skinned mesh
  size_t max_triangles = 4'000'000;           // of the merged skinned mesh
  size_t max_joints = 1024;                   // in the chosen skin
  size_t max_nodes = 100'000;                 // in the whole document
  size_t max_texture_size = 8192;             // width and height of any decoded image, in pixels
  size_t max_images = 64;                     // decoded images
  // Summed over every decoded image (RGBA8: 4 bytes each). The per-side and count limits alone
  // let a 1 MB file of zero-filled PNGs decode to 16 GiB; this default keeps their product.
  size_t max_texture_pixels = size_t{64} * 8192 * 8192;
  size_t max_animations = 1024;               // clips
  size_t max_keyframes = 20'000'000;          // summed over every channel of every clip
  size_t max_accessor_elements = 50'000'000;  // count of any one accessor
  int max_json_depth = 64;                    // nesting of the JSON document
};

// Loads a file. Buffers and images may be embedded (GLB chunk, data: URI) or relative URIs that
// stay inside the file's folder; absolute paths, file: URIs and ".." are rejected.
Asset load_asset_file(const std::string& path, const LoadLimits& limits = {});

// Loads from memory (the server's case): only embedded buffers and images are allowed. `name`
// is used in messages and becomes Asset::name (a file name such as "fox.glb" is fine).
Asset load_asset_bytes(std::span<const uint8_t> bytes, const std::string& name,
                       const LoadLimits& limits = {});

}  // namespace a3d::asset
