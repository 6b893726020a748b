# ct_animate_c: the C API example (codetalker_c.h only). Part of the codetalker build
# (build/examples/ct_animate_c), or a project of its own against an installed codetalker:
#   cmake -S examples/c -B build-example -DCMAKE_PREFIX_PATH=<install prefix> && cmake --build build-example
cmake_minimum_required(VERSION 3.18)
if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR)
  project(ct_animate_c LANGUAGES C)
  find_package(codetalker REQUIRED)
endif()

add_executable(ct_animate_c animate.c)
set_target_properties(ct_animate_c PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_link_libraries(ct_animate_c PRIVATE codetalker::codetalker)
