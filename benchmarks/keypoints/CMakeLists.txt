if(NOT benchmark_FOUND OR NOT TARGET a3d_test_support)  # the pairs load shared assets via test support
  return()
endif()
add_executable(bench_keypoints bench_keypoints.cpp ${PROJECT_SOURCE_DIR}/tests/keypoints/render_pairs.cpp)
target_include_directories(bench_keypoints PRIVATE ${PROJECT_SOURCE_DIR}/tests/keypoints)
target_link_libraries(bench_keypoints PRIVATE a3d_pipeline a3d_solve a3d_keypoints a3d_render a3d_asset a3d_test_support benchmark::benchmark)
