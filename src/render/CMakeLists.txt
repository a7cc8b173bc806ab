# Shaders: GLSL in shaders/, compiled at build time to SPIR-V headers embedded in the library.
set(A3D_RENDER_SHADERS skin.vert visibility.vert visibility.frag)
set(A3D_RENDER_SHADER_DIR ${CMAKE_CURRENT_BINARY_DIR}/spirv)
set(A3D_RENDER_SHADER_HEADERS "")
foreach(shader IN LISTS A3D_RENDER_SHADERS)
  string(REPLACE "." "_" symbol ${shader})
  set(header ${A3D_RENDER_SHADER_DIR}/${symbol}.h)
  add_custom_command(
    OUTPUT ${header}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${A3D_RENDER_SHADER_DIR}
    COMMAND ${GLSLANG_VALIDATOR} -V --target-env vulkan1.1 --vn kSpirv_${symbol}
            -o ${header} ${CMAKE_CURRENT_SOURCE_DIR}/shaders/${shader}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/shaders/${shader} ${CMAKE_CURRENT_SOURCE_DIR}/shaders/common.glsl
    COMMENT "glslang: ${shader}"
    VERBATIM)
  list(APPEND A3D_RENDER_SHADER_HEADERS ${header})
endforeach()
add_custom_target(a3d_render_shaders DEPENDS ${A3D_RENDER_SHADER_HEADERS})

add_library(a3d_render STATIC
  camera.cpp
  vulkan_device.cpp
  gpu_mesh.cpp
  renderer.cpp
  host_resolve.cpp
  image_pool.cpp
  triangle_cull.cpp
  shaders.cpp
  visualize.cpp)
add_dependencies(a3d_render a3d_render_shaders)
target_include_directories(a3d_render PRIVATE ${A3D_RENDER_SHADER_DIR})
target_link_libraries(a3d_render PUBLIC a3d_asset a3d_core a3d_opencv Eigen3::Eigen PRIVATE Vulkan::Vulkan)
