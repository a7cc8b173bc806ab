add_library(a3d_core STATIC error.cpp progress.cpp threads.cpp sha256.cpp)
target_include_directories(a3d_core PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(a3d_core PUBLIC spdlog::spdlog fmt::fmt Threads::Threads)
target_link_libraries(a3d_core PRIVATE PkgConfig::A3D_LIBCRYPTO)
