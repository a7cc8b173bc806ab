a3d_add_test(test_pipeline SOURCES pipeline_test.cpp text_mode_test.cpp LIBS a3d_pipeline)
