# Benchmark programs, one folder per room; each room's REPORT.md records its runs and
# benchmarks/REPORT.md is the index and scoreboard.
file(GLOB A3D_BENCH_ROOMS LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir IN LISTS A3D_BENCH_ROOMS)
  if(IS_DIRECTORY ${dir} AND EXISTS ${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
