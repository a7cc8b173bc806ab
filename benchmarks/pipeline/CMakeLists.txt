# bench_pipeline: the text-mode Articulate job per stage, one prompt vs N prompts with the shared
# inversion vs N uncached jobs (seeded random weights; see REPORT.md).
add_executable(bench_pipeline pipeline_bench.cpp)
target_link_libraries(bench_pipeline PRIVATE a3d_pipeline)
