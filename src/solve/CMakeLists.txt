# The pose solve: Ceres with analytic Jacobians.
add_library(a3d_solve STATIC
  joint_selection.cpp
  solve_rig.cpp
  reprojection_cost.cpp
  solve.cpp
  correspondences_io.cpp
  recovery.cpp)
target_link_libraries(a3d_solve
  PUBLIC a3d_asset a3d_render a3d_core Eigen3::Eigen Ceres::ceres
  PRIVATE nlohmann_json::nlohmann_json spdlog::spdlog)

# The reference's optimiser (Adam through libtorch autograd), kept apart so that the solve itself
# does not link libtorch; only the benchmark compares against it.
add_library(a3d_solve_adam STATIC adam_baseline.cpp)
target_link_libraries(a3d_solve_adam
  PUBLIC a3d_solve
  PRIVATE ${TORCH_LIBRARIES} spdlog::spdlog)
