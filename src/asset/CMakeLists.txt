# tinygltf (with stb_image/stb_image_write) is compiled once, in tinygltf_impl.cpp, and stays private
# to this room: other rooms see only model.h and the loader/saver API.
add_library(a3d_asset STATIC
  pose.cpp
  animation.cpp
  accessor_reader.cpp
  gltf_precheck.cpp
  asset_builder.cpp
  gltf_io.cpp
  gltf_append.cpp
  gltf_save.cpp
  sample.cpp
  tinygltf_impl.cpp)
target_link_libraries(a3d_asset PUBLIC a3d_core Eigen3::Eigen PRIVATE a3d_tinygltf spdlog::spdlog fmt::fmt)
