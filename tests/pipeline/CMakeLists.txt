a3d_add_test(test_pipeline SOURCES pipeline_test.cpp text_mode_test.cpp LIBS a3d_pipeline)

# The README's demo in its quick form, so CI runs it (needs the tool; finds the vocabulary in the
# shared data folder for its seeded tiny model).
add_test(NAME pipeline_demo_quick COMMAND ${PROJECT_SOURCE_DIR}/scripts/demo --quick)
set_tests_properties(pipeline_demo_quick PROPERTIES TIMEOUT 300
  ENVIRONMENT "A3D_BUILD_DIR=${PROJECT_BINARY_DIR};A3D_DEMO_OUT=${CMAKE_CURRENT_BINARY_DIR}/demo-quick;A3D_SHARED_DIR=${A3D_SHARED_DIR_DEFAULT}"
  FAIL_REGULAR_EXPRESSION "text mode skipped")
