# Keypoints and correspondences. Only superanimal_model.cpp and features_torch.cpp include libtorch;
# everything else (interface, lifting, classical matcher, decoding, matching) is torch-free.
set(A3D_KEYPOINTS_SOURCES
  correspondence.cpp
  lifting.cpp
  masks.cpp
  texture.cpp
  texture_twins.cpp
  local_consistency.cpp
  flow_seeds.cpp
  patch_correlator.cpp
  guided_matching.cpp
  pose_guided.cpp
  classical.cpp
  features.cpp
  superanimal.cpp
  superanimal_model.cpp
  features_torch.cpp
  find_correspondences.cpp
  silhouette.cpp
)
add_library(a3d_keypoints STATIC ${A3D_KEYPOINTS_SOURCES})
target_link_libraries(a3d_keypoints PUBLIC a3d_render a3d_asset a3d_core a3d_opencv Eigen3::Eigen
                      a3d_diffusion ${TORCH_LIBRARIES} PRIVATE spdlog::spdlog nlohmann_json::nlohmann_json)
