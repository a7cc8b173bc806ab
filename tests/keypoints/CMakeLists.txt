# Keypoint tests. The TorchScript tests need fixtures that tools/make_superanimal_fixture.py makes
# with Debian's python3-torch (seeded random weights); a CTest fixture runs it before them.
a3d_add_test(test_keypoints
  SOURCES superanimal_test.cpp features_test.cpp features_torch_test.cpp local_consistency_test.cpp
          guided_matching_test.cpp flow_seeds_test.cpp pose_guided_test.cpp texture_twins_test.cpp
          silhouette_test.cpp
  LIBS a3d_keypoints)

a3d_add_test(test_keypoints_render
  SOURCES classical_render_test.cpp pose_guided_render_test.cpp render_pairs.cpp
  LIBS a3d_keypoints a3d_render a3d_asset a3d_pipeline)

# The interpreter that has torch: Debian's python3-torch lives in the system interpreter, which a
# user-level python3 (pyenv, venv) earlier on PATH may hide.
set(A3D_TORCH_PYTHON "")
find_program(A3D_PATH_PYTHON3 python3)
foreach(candidate IN ITEMS ${A3D_PATH_PYTHON3} /usr/bin/python3)
  if(candidate AND NOT A3D_TORCH_PYTHON)
    execute_process(COMMAND ${candidate} -c "import torch" RESULT_VARIABLE has_torch OUTPUT_QUIET ERROR_QUIET)
    if(has_torch EQUAL 0)
      set(A3D_TORCH_PYTHON ${candidate})
    endif()
  endif()
endforeach()
if(NOT A3D_TORCH_PYTHON)
  message(WARNING "no python3 with torch (Debian python3-torch): the keypoint TorchScript fixtures cannot be made")
  set(A3D_TORCH_PYTHON python3)
endif()

set(A3D_KEYPOINTS_FIXTURE_DIR ${CMAKE_CURRENT_BINARY_DIR}/torchscript_fixture)
add_test(NAME keypoints_torchscript_fixture
         COMMAND ${A3D_TORCH_PYTHON} ${PROJECT_SOURCE_DIR}/tools/make_superanimal_fixture.py
                 --out ${A3D_KEYPOINTS_FIXTURE_DIR})
set_tests_properties(keypoints_torchscript_fixture PROPERTIES
  FIXTURES_SETUP keypoints_torchscript_fixture TIMEOUT 600)

add_executable(test_keypoints_torchscript torchscript_test.cpp)
target_link_libraries(test_keypoints_torchscript PRIVATE a3d_test_support GTest::gtest_main a3d_keypoints
                      nlohmann_json::nlohmann_json)
target_compile_definitions(test_keypoints_torchscript PRIVATE
  A3D_KEYPOINTS_FIXTURE_DIR="${A3D_KEYPOINTS_FIXTURE_DIR}")
gtest_discover_tests(test_keypoints_torchscript DISCOVERY_TIMEOUT 120
  PROPERTIES TIMEOUT 900 FIXTURES_REQUIRED keypoints_torchscript_fixture)
