# What --out writes (GLBs, PNGs through OpenCV's imgcodecs, JSON), a library so a test can check
# the layout without a server.
add_library(a3d_client_outputs STATIC outputs.cpp)
target_include_directories(a3d_client_outputs PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(a3d_client_outputs PUBLIC a3d_proto PRIVATE a3d_core a3d_opencv nlohmann_json::nlohmann_json)

# The CLI binary is called `articulate3d`; the CMake target has another name because `articulate3d`
# is the library. It needs only the generated API (a3d_proto), the command-line helpers, the
# output writer and a3d_core.
add_executable(articulate3d-cli main.cpp)
set_target_properties(articulate3d-cli PROPERTIES OUTPUT_NAME articulate3d)
target_link_libraries(articulate3d-cli PRIVATE a3d_proto a3d_tool_args a3d_client_outputs a3d_core)

# The Python client's stubs, generated at build time next to the package (client/python).
find_program(A3D_GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(A3D_GRPC_PYTHON_PLUGIN)
  set(A3D_PYTHON_OUT ${CMAKE_BINARY_DIR}/python)
  set(A3D_PYTHON_STUBS
    ${A3D_PYTHON_OUT}/articulate3d/v1/articulate3d_pb2.py
    ${A3D_PYTHON_OUT}/articulate3d/v1/articulate3d_pb2_grpc.py
    ${A3D_PYTHON_OUT}/health_pb2.py
    ${A3D_PYTHON_OUT}/health_pb2_grpc.py)
  add_custom_command(
    OUTPUT ${A3D_PYTHON_STUBS}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${A3D_PYTHON_OUT}
    COMMAND ${A3D_PROTOC} -I${PROJECT_SOURCE_DIR}/proto --python_out=${A3D_PYTHON_OUT}
            --grpc_python_out=${A3D_PYTHON_OUT}
            --plugin=protoc-gen-grpc_python=${A3D_GRPC_PYTHON_PLUGIN}
            ${PROJECT_SOURCE_DIR}/proto/articulate3d/v1/articulate3d.proto
    # Python's `grpc` package owns the grpc.* namespace, so the health stubs are top-level.
    COMMAND ${A3D_PROTOC} -I${PROJECT_SOURCE_DIR}/proto/grpc/health/v1 --python_out=${A3D_PYTHON_OUT}
            --grpc_python_out=${A3D_PYTHON_OUT}
            --plugin=protoc-gen-grpc_python=${A3D_GRPC_PYTHON_PLUGIN}
            ${PROJECT_SOURCE_DIR}/proto/grpc/health/v1/health.proto
    DEPENDS ${PROJECT_SOURCE_DIR}/proto/articulate3d/v1/articulate3d.proto
            ${PROJECT_SOURCE_DIR}/proto/grpc/health/v1/health.proto
    COMMENT "protoc: Python stubs")
  add_custom_target(a3d_python_stubs ALL DEPENDS ${A3D_PYTHON_STUBS})
endif()

# The Blender add-on as an installable zip (scripts/package-blender-addon), with the Python client
# and the stubs above inside it.
if(A3D_GRPC_PYTHON_PLUGIN)
  set(A3D_BLENDER_ADDON_ZIP ${CMAKE_BINARY_DIR}/articulate3d_blender.zip CACHE INTERNAL "")
  file(GLOB A3D_BLENDER_ADDON_SOURCES CONFIGURE_DEPENDS
    ${CMAKE_CURRENT_SOURCE_DIR}/blender/articulate3d_blender/*.py
    ${CMAKE_CURRENT_SOURCE_DIR}/python/articulate3d_client/*.py)
  add_custom_command(
    OUTPUT ${A3D_BLENDER_ADDON_ZIP}
    COMMAND ${CMAKE_COMMAND} -E env A3D_BUILD_DIR=${CMAKE_BINARY_DIR}
            ${PROJECT_SOURCE_DIR}/scripts/package-blender-addon ${A3D_BLENDER_ADDON_ZIP}
    DEPENDS ${A3D_PYTHON_STUBS} ${A3D_BLENDER_ADDON_SOURCES}
            ${CMAKE_CURRENT_SOURCE_DIR}/blender/README.md
            ${PROJECT_SOURCE_DIR}/scripts/package-blender-addon
    COMMENT "Blender add-on zip")
  add_custom_target(a3d_blender_addon ALL DEPENDS ${A3D_BLENDER_ADDON_ZIP})
endif()
