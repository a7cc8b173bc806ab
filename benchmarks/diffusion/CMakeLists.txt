# bench_diffusion: full-size (sd-v2.1-base-4view) seeded random weights, one case per process so
# that each case's peak RSS is its own. See REPORT.md.
add_executable(bench_diffusion diffusion_bench.cpp)
target_link_libraries(bench_diffusion PRIVATE a3d_diffusion)

# bench_bf16_peak: this CPU's bf16 ceiling (a vdpbf16ps loop) and oneDNN's bf16 matmul and
# convolution at the UNet's and VAE's shapes, on OpenMP threads (the runtime Debian's oneDNN is
# built on). No libtorch, so it builds in seconds. See REPORT.md, "The measured bf16 peak".
find_package(OpenMP REQUIRED COMPONENTS CXX)
add_executable(bench_bf16_peak bf16_peak_bench.cpp)
target_link_libraries(bench_bf16_peak PRIVATE a3d_tool_args DNNL::dnnl OpenMP::OpenMP_CXX)
