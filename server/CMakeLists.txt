# The gRPC service. Debian 12's gRPC 1.51 ships a CMake config, but not every build of it does, so
# gRPC and protobuf are found with pkg-config; reflection has no .pc file and is found directly.
find_package(PkgConfig REQUIRED)
pkg_check_modules(A3D_GRPCPP REQUIRED IMPORTED_TARGET GLOBAL grpc++)
pkg_check_modules(A3D_PROTOBUF REQUIRED IMPORTED_TARGET GLOBAL protobuf)
pkg_check_modules(A3D_SQLITE REQUIRED IMPORTED_TARGET GLOBAL sqlite3)
# libpq (Debian libpq-dev): the client of the PostgreSQL job store that replicas share.
pkg_check_modules(A3D_LIBPQ REQUIRED IMPORTED_TARGET GLOBAL libpq)
find_library(A3D_GRPCPP_REFLECTION grpc++_reflection REQUIRED)

find_program(A3D_PROTOC protoc REQUIRED)
find_program(A3D_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
# Debian builds cpp-httplib as a shared library (libcpp-httplib.so), with a .pc file.
pkg_check_modules(A3D_HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)

# All generated code (messages + service stubs) lives in this one library, so the heavy generated
# translation units compile once and every server, client and test target links them.
set(A3D_PROTO_DIR ${PROJECT_SOURCE_DIR}/proto)
set(A3D_PROTO_FILES articulate3d/v1/articulate3d.proto grpc/health/v1/health.proto)
set(A3D_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(A3D_PROTO_SOURCES "")
foreach(proto IN LISTS A3D_PROTO_FILES)
  string(REGEX REPLACE "\\.proto$" "" stem ${proto})
  set(outputs ${A3D_PROTO_OUT}/${stem}.pb.cc ${A3D_PROTO_OUT}/${stem}.pb.h
              ${A3D_PROTO_OUT}/${stem}.grpc.pb.cc ${A3D_PROTO_OUT}/${stem}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${outputs}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${A3D_PROTO_OUT}
    COMMAND ${A3D_PROTOC} -I${A3D_PROTO_DIR} --cpp_out=${A3D_PROTO_OUT} --grpc_out=${A3D_PROTO_OUT}
            --plugin=protoc-gen-grpc=${A3D_GRPC_CPP_PLUGIN} ${A3D_PROTO_DIR}/${proto}
    DEPENDS ${A3D_PROTO_DIR}/${proto}
    COMMENT "protoc ${proto}")
  list(APPEND A3D_PROTO_SOURCES ${outputs})
endforeach()
add_library(a3d_proto STATIC ${A3D_PROTO_SOURCES})
# job_state.h (hand-written, beside the .proto) is part of the API library too.
target_include_directories(a3d_proto SYSTEM PUBLIC ${A3D_PROTO_OUT} ${A3D_PROTO_DIR})
target_link_libraries(a3d_proto PUBLIC PkgConfig::A3D_GRPCPP PkgConfig::A3D_PROTOBUF)
# Generated code is not ours to warn about, and -O1 compiles it much faster than -O2/-O3 for no
# measurable difference in the RPC path.
target_compile_options(a3d_proto PRIVATE -w -O1)

# The server's parts: config, job store + scheduler, stages, auth, metrics, service.
add_library(a3d_server STATIC
  config.cpp
  error_map.cpp
  logging.cpp
  asset_store.cpp
  job_store.cpp
  job_store_sqlite.cpp
  job_store_postgres.cpp
  job_store_postgres_queue.cpp
  pg.cpp
  job_manager.cpp
  job_manager_shared.cpp
  data_quota.cpp
  stages.cpp
  diagnostic_stage.cpp
  resident.cpp
  auth.cpp
  metrics.cpp
  metrics_http.cpp
  service.cpp
  server_app.cpp)
target_include_directories(a3d_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(a3d_server
  PUBLIC a3d_proto a3d_core nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::A3D_SQLITE PkgConfig::A3D_LIBPQ PkgConfig::A3D_LIBCRYPTO PkgConfig::A3D_HTTPLIB ${A3D_GRPCPP_REFLECTION})
target_compile_definitions(a3d_server PRIVATE A3D_VERSION="${PROJECT_VERSION}")

# Every stage: Render and SolvePose on the renderer and solver, DetectKeypoints, Generate and
# Articulate on the model rooms and the resident MVDream model. A stage whose device or model is
# missing at run time reports NOT_SERVING with the reason; none is left out at build time.
target_sources(a3d_server PRIVATE render_stage.cpp stage_views.cpp image_codec.cpp solve_stage.cpp
               stage_convert.cpp keypoints_stage.cpp generate_stage.cpp articulate_stage.cpp
               resident_model.cpp)
target_link_libraries(a3d_server
  PUBLIC a3d_opencv
  PRIVATE a3d_render a3d_asset a3d_solve a3d_pipeline a3d_keypoints a3d_diffusion ${TORCH_LIBRARIES})

add_executable(articulate3d-server main.cpp)
target_link_libraries(articulate3d-server PRIVATE a3d_server)
