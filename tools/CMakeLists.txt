# Command-line helpers of the CLI and the tool: the option parser and the progress display.
add_library(a3d_tool_args STATIC args.cpp progress_bar.cpp)
# Included as "tools/args.h" from outside tools/ (the client, tests, benchmarks).
target_include_directories(a3d_tool_args PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(a3d_tool_args PUBLIC a3d_core fmt::fmt)

# run-module: one diffusion module on tensors from a file (parity with the goldens; the diffusion
# tests call it directly).
add_library(a3d_tool_run_module STATIC run_module.cpp)
target_include_directories(a3d_tool_run_module PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(a3d_tool_run_module PUBLIC a3d_diffusion PRIVATE nlohmann_json::nlohmann_json)

# The RSActrl command-line options, shared by the sampling commands and held equal to the server's
# reading of a request by a test.
add_library(a3d_tool_rsactrl STATIC rsactrl_args.cpp)
target_link_libraries(a3d_tool_rsactrl PUBLIC a3d_tool_args a3d_diffusion)

file(GLOB A3D_TOOL_COMMANDS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)
add_executable(articulate3d-tool main.cpp ${A3D_TOOL_COMMANDS})
target_link_libraries(articulate3d-tool PRIVATE articulate3d a3d_tool_args a3d_tool_rsactrl a3d_tool_run_module)
