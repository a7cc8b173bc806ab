# RPC overhead, streaming event latency and a bounded load test against a real server process.
# Run: bench_server [--clients 32] [--seconds 60]; results go to benchmarks/server/REPORT.md by hand.
add_executable(bench_server bench_server.cpp ${PROJECT_SOURCE_DIR}/tests/server/server_process.cpp)
target_include_directories(bench_server PRIVATE ${PROJECT_SOURCE_DIR}/tests/server)
target_link_libraries(bench_server PRIVATE a3d_server a3d_tool_args)
add_dependencies(bench_server articulate3d-server)
target_compile_definitions(bench_server PRIVATE
  A3D_SERVER_BINARY="$<TARGET_FILE:articulate3d-server>"
  A3D_SHARED_DIR_DEFAULT="${PROJECT_SOURCE_DIR}/../shared")
# The direct-call baseline of the Render RPC needs the renderer itself.
target_link_libraries(bench_server PRIVATE a3d_render a3d_asset)

# Soak: 5,000 mixed jobs through a real server, its RSS every 500 (issue 24: memory must be flat).
# Run: bench_server_soak [--jobs 5000] [--clients 4] [--every 500]; results in REPORT.md.
add_executable(bench_server_soak bench_server_soak.cpp ${PROJECT_SOURCE_DIR}/tests/server/server_process.cpp)
target_include_directories(bench_server_soak PRIVATE ${PROJECT_SOURCE_DIR}/tests/server)
target_link_libraries(bench_server_soak PRIVATE a3d_server a3d_tool_args)
add_dependencies(bench_server_soak articulate3d-server)
target_compile_definitions(bench_server_soak PRIVATE
  A3D_SERVER_BINARY="$<TARGET_FILE:articulate3d-server>"
  A3D_SHARED_DIR_DEFAULT="${PROJECT_SOURCE_DIR}/../shared")

# Replicas sharing one PostgreSQL job store (a throw-away cluster, tests/server/pg_cluster.h).
# Run: bench_replicas [--clients 16] [--seconds 10] [--trials 3]; results in replicas_REPORT.md.
add_executable(bench_replicas bench_replicas.cpp ${PROJECT_SOURCE_DIR}/tests/server/server_process.cpp
               ${PROJECT_SOURCE_DIR}/tests/server/pg_cluster.cpp)
target_include_directories(bench_replicas PRIVATE ${PROJECT_SOURCE_DIR}/tests/server)
target_link_libraries(bench_replicas PRIVATE a3d_server a3d_tool_args)
add_dependencies(bench_replicas articulate3d-server)
target_compile_definitions(bench_replicas PRIVATE
  A3D_SERVER_BINARY="$<TARGET_FILE:articulate3d-server>"
  A3D_SHARED_DIR_DEFAULT="${PROJECT_SOURCE_DIR}/../shared")
