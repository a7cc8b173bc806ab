# Deployer tools: tools/convert_checkpoint.py and scripts/fetch-weights, tested with Debian's
# python3 (python3-torch, python3-numpy) on a tiny checkpoint with the real key names.
find_program(A3D_DEBIAN_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT A3D_DEBIAN_PYTHON3)
  find_program(A3D_DEBIAN_PYTHON3 NAMES python3 REQUIRED)
endif()
get_filename_component(A3D_TOOLS_TEST_SHARED ${PROJECT_SOURCE_DIR}/../shared ABSOLUTE)
if(DEFINED ENV{A3D_SHARED_DIR})
  set(A3D_TOOLS_TEST_SHARED $ENV{A3D_SHARED_DIR})
endif()

# One CTest test per test class, so they run in parallel.
foreach(suite ArchitectureTest ConvertTest FetchWeightsTest)
  add_test(NAME tools_convert_checkpoint_${suite}
           COMMAND ${A3D_DEBIAN_PYTHON3} -m unittest -v test_convert_checkpoint.${suite}
           WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})
  set_tests_properties(tools_convert_checkpoint_${suite} PROPERTIES
    TIMEOUT 600
    ENVIRONMENT "A3D_SOURCE_DIR=${PROJECT_SOURCE_DIR};A3D_SHARED_DIR=${A3D_TOOLS_TEST_SHARED};PYTHONDONTWRITEBYTECODE=1")
endforeach()

# The C++ loader on the converter's output (a fixture converts the goldens' tiny weights first).
set(A3D_CONVERTED_TINY_DIR ${CMAKE_CURRENT_BINARY_DIR}/converted_tiny)
add_test(NAME tools_convert_tiny_goldens
         COMMAND ${A3D_DEBIAN_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/convert_tiny_goldens.py
                 ${A3D_CONVERTED_TINY_DIR})
set_tests_properties(tools_convert_tiny_goldens PROPERTIES
  FIXTURES_SETUP converted_tiny TIMEOUT 600
  ENVIRONMENT "A3D_SOURCE_DIR=${PROJECT_SOURCE_DIR};A3D_SHARED_DIR=${A3D_TOOLS_TEST_SHARED};PYTHONDONTWRITEBYTECODE=1")
add_executable(test_converted_model converted_model_test.cpp)
target_link_libraries(test_converted_model PRIVATE a3d_test_support GTest::gtest_main a3d_diffusion)
add_test(NAME tools_converted_model_loads COMMAND test_converted_model)
set_tests_properties(tools_converted_model_loads PROPERTIES
  FIXTURES_REQUIRED converted_tiny TIMEOUT 600
  ENVIRONMENT "A3D_CONVERTED_TINY_DIR=${A3D_CONVERTED_TINY_DIR}")

# The tools' option parser (tools/args.h).
a3d_add_test(test_tool_args SOURCES args_test.cpp progress_bar_test.cpp LIBS a3d_tool_args)

# The server and the tool read a sampling request into the same RSActrl options.
a3d_add_test(test_rsactrl_resolution SOURCES rsactrl_resolution_test.cpp LIBS a3d_tool_rsactrl a3d_server a3d_keypoints)

# --help on every tool command.
a3d_add_test(test_tool_help SOURCES tool_help_test.cpp)
target_compile_definitions(test_tool_help PRIVATE A3D_TOOL_PATH="$<TARGET_FILE:articulate3d-tool>")
add_dependencies(test_tool_help articulate3d-tool)
