# bench_pipeline: the text-mode Articulate job per stage, one prompt vs N prompts with the shared
# inversion vs N uncached jobs (seeded random weights; see REPORT.md).
add_executable(bench_pipeline pipeline_bench.cpp)
target_link_libraries(bench_pipeline PRIVATE a3d_pipeline)

# bench_pose_quality: the target-image job over every clip frame of the shared assets, the
# single-pass tail beside the refined one (REPORT.md, "Pose quality").
add_executable(bench_pose_quality pose_quality_bench.cpp)
target_link_libraries(bench_pose_quality PRIVATE a3d_pipeline nlohmann_json::nlohmann_json)
