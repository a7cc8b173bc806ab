# bench_rsactrl: RSActrl at full size (sd-v2.1-base-4view, seeded random weights), V = 8. See REPORT.md.
add_executable(bench_rsactrl rsactrl_bench.cpp)
target_link_libraries(bench_rsactrl PRIVATE a3d_diffusion)
target_include_directories(bench_rsactrl PRIVATE ${PROJECT_SOURCE_DIR}/tests/rsactrl)
