# Diffusion room tests: safetensors, schedule, parity of every module with the reference goldens,
# shape generality on a second tiny config, and the run-module tool end to end.
a3d_add_test(diffusion_safetensors_test SOURCES safetensors_test.cpp LIBS a3d_diffusion)
a3d_add_test(diffusion_parity_test SOURCES unet_parity_test.cpp vae_text_parity_test.cpp ddim_parity_test.cpp LIBS a3d_diffusion)
a3d_add_test(diffusion_generality_test SOURCES generality_test.cpp model_dir_test.cpp LIBS a3d_diffusion a3d_tool_run_module)
a3d_add_test(diffusion_precision_test SOURCES precision_test.cpp features_test.cpp tensor_allocator_test.cpp layers_test.cpp attention_test.cpp group_norm_test.cpp LIBS a3d_diffusion)
# The tool itself, end to end (the target exists whenever tools/ is part of the build).
if(TARGET articulate3d-tool)
  a3d_add_test(diffusion_tool_test SOURCES tool_test.cpp LIBS a3d_diffusion)
  target_compile_definitions(diffusion_tool_test PRIVATE A3D_TOOL_PATH="$<TARGET_FILE:articulate3d-tool>")
  add_dependencies(diffusion_tool_test articulate3d-tool)
endif()
