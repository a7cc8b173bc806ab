# Ground-truth recovery of the pose solve, the Adam baseline and the linear-solver choice; writes
# benchmarks/solve/REPORT.md when run with --out.
add_executable(bench_solve_recovery recovery_bench.cpp)
target_compile_definitions(bench_solve_recovery PRIVATE A3D_SHARED_DIR_DEFAULT="${PROJECT_SOURCE_DIR}/../shared")
target_link_libraries(bench_solve_recovery PRIVATE a3d_solve a3d_solve_adam a3d_asset a3d_render spdlog::spdlog fmt::fmt)
