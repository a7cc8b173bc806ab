# Every .cpp of the room belongs to a3d_diffusion (several engineers add files here).
file(GLOB A3D_DIFFUSION_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
find_package(ZLIB REQUIRED)
add_library(a3d_diffusion STATIC ${A3D_DIFFUSION_SOURCES})
target_link_libraries(a3d_diffusion PUBLIC a3d_core ${TORCH_LIBRARIES} nlohmann_json::nlohmann_json
                      PRIVATE ZLIB::ZLIB DNNL::dnnl)
