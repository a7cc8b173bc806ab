# All third-party dependencies come from Debian 12 packages (scripts/setup installs them).
find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Ceres REQUIRED)
find_package(PkgConfig REQUIRED)
# OpenSSL's libcrypto (libssl-dev, which gRPC needs anyway): SHA-256 in src/core, random job ids.
pkg_check_modules(A3D_LIBCRYPTO REQUIRED IMPORTED_TARGET GLOBAL libcrypto)
# OpenCV: only the modules we use (Debian's libopencv-dev meta package, which carries the CMake
# config, would pull in all of OpenCV), found directly.
find_path(OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
add_library(a3d_opencv INTERFACE)
target_include_directories(a3d_opencv SYSTEM INTERFACE ${OPENCV_INCLUDE_DIR})
foreach(module core imgproc imgcodecs features2d calib3d flann video)
  find_library(OPENCV_${module}_LIBRARY opencv_${module} REQUIRED)
  target_link_libraries(a3d_opencv INTERFACE ${OPENCV_${module}_LIBRARY})
endforeach()
find_package(Vulkan REQUIRED)
find_package(Torch REQUIRED)  # Debian's libtorch-dev ships TorchConfig.cmake
# oneDNN, the library Debian's libtorch runs its convolutions on (libdnnl-dev; the same libdnnl.so.2
# libtorch links): the attention products call it directly for bf16 inputs with f32 scores.
find_package(dnnl CONFIG REQUIRED)
find_package(GTest)
find_package(benchmark)

# tinygltf is header-only in Debian (libtinygltf-dev); it needs nlohmann json and stb.
find_path(TINYGLTF_INCLUDE_DIR tiny_gltf.h PATH_SUFFIXES tinygltf REQUIRED)
find_path(STB_INCLUDE_DIR stb_image.h PATH_SUFFIXES stb REQUIRED)
add_library(a3d_tinygltf INTERFACE)
target_include_directories(a3d_tinygltf SYSTEM INTERFACE ${TINYGLTF_INCLUDE_DIR} ${STB_INCLUDE_DIR})
target_link_libraries(a3d_tinygltf INTERFACE nlohmann_json::nlohmann_json)

find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)
