# The gRPC service. Debian 12's gRPC 1.51 ships a CMake config, but not every build of it does, so
# gRPC and protobuf are found with pkg-config; reflection has no .pc file and is found directly.
find_package(PkgConfig REQUIRED)
pkg_check_modules(A3D_GRPCPP REQUIRED IMPORTED_TARGET GLOBAL grpc++)
pkg_check_modules(A3D_PROTOBUF REQUIRED IMPORTED_TARGET GLOBAL protobuf)
pkg_check_modules(A3D_SQLITE REQUIRED IMPORTED_TARGET GLOBAL sqlite3)
# libpq (Debian libpq-dev): the client of the PostgreSQL job store that replicas share.
pkg_check_modules(A3D_LIBPQ REQUIRED IMPORTED_TARGET GLOBAL libpq)
pkg_check_modules(A3D_LIBCRYPTO REQUIRED IMPORTED_TARGET GLOBAL libcrypto)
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

# Stages plug in as their rooms land: a stage is compiled in only once its library has the
# implementation (so the server builds at every point of the project's history).
get_target_property(A3D_RENDER_SOURCES a3d_render SOURCES)
get_target_property(A3D_ASSET_SOURCES a3d_asset SOURCES)
option(A3D_SERVER_WITH_RENDER "Serve the Render stage when src/render has its renderer" ON)
if(A3D_SERVER_WITH_RENDER AND A3D_RENDER_SOURCES MATCHES "renderer\\.cpp"
   AND A3D_ASSET_SOURCES MATCHES "gltf_io\\.cpp")
  target_sources(a3d_server PRIVATE render_stage.cpp stage_views.cpp image_codec.cpp)
  target_link_libraries(a3d_server PRIVATE a3d_render a3d_asset PUBLIC a3d_opencv)
  # PUBLIC: the tests check the Render RPC for real when it is built in.
  target_compile_definitions(a3d_server PUBLIC A3D_SERVER_HAVE_RENDER=1)
  set(A3D_SERVER_RENDER_BUILT ON)
endif()
option(A3D_SERVER_WITH_SOLVE "Serve the SolvePose stage when src/solve has its solver" ON)
if(A3D_SERVER_WITH_SOLVE AND A3D_SERVER_RENDER_BUILT AND TARGET a3d_solve)
  get_target_property(A3D_SOLVE_SOURCES a3d_solve SOURCES)
  if(A3D_SOLVE_SOURCES MATCHES "solve\\.cpp")
    target_sources(a3d_server PRIVATE solve_stage.cpp)
    target_link_libraries(a3d_server PRIVATE a3d_solve)
    target_compile_definitions(a3d_server PUBLIC A3D_SERVER_HAVE_SOLVE=1)
  endif()
endif()

# DetectKeypoints, Generate and Articulate: the model rooms (keypoints, diffusion RSActrl, the
# pipeline) and the resident MVDream model. Only these files include libtorch headers.
option(A3D_SERVER_WITH_MODELS "Serve DetectKeypoints, Generate and Articulate when their rooms are built" ON)
if(A3D_SERVER_WITH_MODELS AND A3D_SERVER_RENDER_BUILT AND TARGET a3d_pipeline AND TARGET a3d_diffusion
   AND TARGET a3d_keypoints)
  target_sources(a3d_server PRIVATE stage_convert.cpp keypoints_stage.cpp generate_stage.cpp
                 articulate_stage.cpp resident_model.cpp)
  target_link_libraries(a3d_server PRIVATE a3d_pipeline a3d_keypoints a3d_diffusion ${TORCH_LIBRARIES})
  target_compile_definitions(a3d_server PUBLIC A3D_SERVER_HAVE_KEYPOINTS=1 A3D_SERVER_HAVE_GENERATE=1
                             A3D_SERVER_HAVE_ARTICULATE=1)
endif()

add_executable(articulate3d-server main.cpp)
target_link_libraries(articulate3d-server PRIVATE a3d_server)
