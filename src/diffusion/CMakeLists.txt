# Every .cpp of the room belongs to a3d_diffusion (several engineers add files here).
file(GLOB A3D_DIFFUSION_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
find_package(ZLIB REQUIRED)
add_library(a3d_diffusion STATIC ${A3D_DIFFUSION_SOURCES})
target_link_libraries(a3d_diffusion PUBLIC a3d_core ${TORCH_LIBRARIES} nlohmann_json::nlohmann_json
                      PRIVATE ZLIB::ZLIB DNNL::dnnl)
# No FP exceptions are ever enabled, so comparisons need not be kept as branches: this lets GCC
# vectorise the clamp in GroupNorm's SiLU loop (3x faster there).
set_source_files_properties(group_norm.cpp PROPERTIES COMPILE_OPTIONS -fno-trapping-math)
