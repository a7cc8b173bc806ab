# Fast, tensor-only checks of RSActrl's pieces, and the generation driver on the tiny model.
a3d_add_test(test_rsactrl SOURCES rsactrl_attention_test.cpp rsactrl_schedule_test.cpp
             LIBS a3d_diffusion)
a3d_add_test(test_rsactrl_generate SOURCES rsactrl_generate_test.cpp
             LIBS a3d_diffusion)
# The generate command end to end (the target exists whenever tools/ is part of the build).
if(TARGET articulate3d-tool)
  a3d_add_test(test_rsactrl_tool SOURCES rsactrl_tool_test.cpp LIBS nlohmann_json::nlohmann_json)
  target_compile_definitions(test_rsactrl_tool PRIVATE A3D_TOOL_PATH="$<TARGET_FILE:articulate3d-tool>")
  add_dependencies(test_rsactrl_tool articulate3d-tool)
endif()
