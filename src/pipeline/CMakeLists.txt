# text_mode.cpp is the room's only translation unit that includes libtorch headers (through rsactrl.h).
add_library(a3d_pipeline STATIC articulation_cache.cpp contact_sheet.cpp evaluation.cpp job.cpp refine.cpp tail.cpp
            target_mode.cpp text_mode.cpp)
target_link_libraries(a3d_pipeline PUBLIC a3d_asset a3d_render a3d_keypoints a3d_solve a3d_diffusion a3d_core
                      a3d_opencv PRIVATE spdlog::spdlog)
