cmake_minimum_required(VERSION 3.18)
project(codetalker VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# Everything position-independent: the static libraries go into libcodetalker.so and the
# Python module too, and one setting keeps the shared precompiled header valid everywhere.
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CODETALKER_BUILD_TESTS "Build the test suite" ON)
option(CODETALKER_WITH_TORCH "Build the model layers (needs LibTorch)" ON)

set(CODETALKER_WARNINGS -Wall -Wextra -Wpedantic $<$<CXX_COMPILER_ID:GNU>:-Wshadow=local> -Wno-unused-parameter)

include(GNUInstallDirs)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(ZLIB REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json REQUIRED)
pkg_check_modules(SNDFILE REQUIRED IMPORTED_TARGET sndfile)
pkg_check_modules(SOXR REQUIRED IMPORTED_TARGET soxr)
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)
pkg_check_modules(XXHASH REQUIRED IMPORTED_TARGET libxxhash)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
pkg_check_modules(LIBARCHIVE REQUIRED IMPORTED_TARGET libarchive)
pkg_check_modules(FFMPEG REQUIRED IMPORTED_TARGET libavformat libavcodec libswresample libavutil)
pkg_check_modules(ESPEAK REQUIRED IMPORTED_TARGET espeak-ng)
# Characters (src/io/scene*.cpp): glTF, meshopt, Draco, Assimp; Eigen for src/geometry.
find_package(TinyGLTF REQUIRED)
find_package(meshoptimizer REQUIRED)
find_package(draco REQUIRED)
find_package(assimp REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# ---- codetalker_io: file formats, no LibTorch (fast to build, fuzzable) ----
file(GLOB CODETALKER_IO_SOURCES CONFIGURE_DEPENDS src/io/*.cpp src/data/*.cpp src/eval/*.cpp)
add_library(codetalker_io STATIC ${CODETALKER_IO_SOURCES})
target_include_directories(codetalker_io PUBLIC include PRIVATE src)
target_compile_options(codetalker_io PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(codetalker_io PUBLIC Threads::Threads
  PRIVATE ZLIB::ZLIB PkgConfig::LIBDEFLATE yaml-cpp PkgConfig::SNDFILE PkgConfig::SOXR PkgConfig::CAIRO nlohmann_json::nlohmann_json
          PkgConfig::LIBARCHIVE PkgConfig::FFMPEG PkgConfig::ESPEAK
          TinyGLTF::TinyGLTF meshoptimizer::meshoptimizer draco::draco assimp::assimp)
set_target_properties(codetalker_io PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_compile_definitions(codetalker_io PUBLIC CODETALKER_VERSION="${PROJECT_VERSION}")

# ---- codetalker_render: headless OpenGL (EGL/Mesa) + FFmpeg video, no LibTorch ----
pkg_check_modules(RENDER_DEPS REQUIRED IMPORTED_TARGET
  egl glesv2 libpng libavformat libavcodec libswscale libavutil)
file(GLOB CODETALKER_RENDER_SOURCES CONFIGURE_DEPENDS src/render/*.cpp)
add_library(codetalker_render STATIC ${CODETALKER_RENDER_SOURCES})
target_include_directories(codetalker_render PUBLIC include PRIVATE src)
target_compile_options(codetalker_render PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(codetalker_render PUBLIC codetalker_io PRIVATE PkgConfig::RENDER_DEPS PkgConfig::CAIRO)

# ---- codetalker_retarget: geometry (alignment, registration, closest points; Eigen) and
# retargeting (a fit, applied as a sparse operator), no LibTorch ----
file(GLOB CODETALKER_RETARGET_SOURCES CONFIGURE_DEPENDS src/geometry/*.cpp src/retarget/*.cpp)
add_library(codetalker_retarget STATIC ${CODETALKER_RETARGET_SOURCES})
target_include_directories(codetalker_retarget PUBLIC include PRIVATE src)
target_compile_options(codetalker_retarget PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(codetalker_retarget PUBLIC codetalker_io
  PRIVATE codetalker_render Eigen3::Eigen nlohmann_json::nlohmann_json PkgConfig::XXHASH)
# SuiteSparse's CHOLMOD (libsuitesparse-dev): the registration's sparse Cholesky, supernodal
# (about 2.5x Eigen's simplicial one on a 23k-vertex template); without it, Eigen's.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse)
find_library(CHOLMOD_LIBRARY cholmod)
if(CHOLMOD_INCLUDE_DIR AND CHOLMOD_LIBRARY)
  find_library(SUITESPARSE_AMD amd)
  find_library(SUITESPARSE_COLAMD colamd)
  find_library(SUITESPARSE_CONFIG suitesparseconfig)
  target_compile_definitions(codetalker_retarget PRIVATE CODETALKER_WITH_CHOLMOD)
  target_include_directories(codetalker_retarget SYSTEM PRIVATE ${CHOLMOD_INCLUDE_DIR})
  target_link_libraries(codetalker_retarget PRIVATE ${CHOLMOD_LIBRARY} ${SUITESPARSE_AMD} ${SUITESPARSE_COLAMD} ${SUITESPARSE_CONFIG})
endif()

# ---- codetalker_rig: blendshape rigs driven by vertex animation (bounded least squares on
# the morph targets; ARKit names; JSON / Live Link CSV weights), no LibTorch ----
file(GLOB CODETALKER_RIG_SOURCES CONFIGURE_DEPENDS src/rig/*.cpp)
add_library(codetalker_rig STATIC ${CODETALKER_RIG_SOURCES})
target_include_directories(codetalker_rig PUBLIC include PRIVATE src)
target_compile_options(codetalker_rig PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(codetalker_rig PUBLIC codetalker_io PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json)

# ---- codetalker_character: a user's character (a retarget fit, cached beside the mesh, and
# optionally a rig) driven by the model's frames, no LibTorch ----
file(GLOB CODETALKER_CHARACTER_SOURCES CONFIGURE_DEPENDS src/character/*.cpp)
add_library(codetalker_character STATIC ${CODETALKER_CHARACTER_SOURCES})
target_include_directories(codetalker_character PUBLIC include PRIVATE src)
target_compile_options(codetalker_character PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(codetalker_character PUBLIC codetalker_io codetalker_retarget codetalker_rig
  PRIVATE nlohmann_json::nlohmann_json)

# ---- codetalker_serve: the user study (web server, SQLite store, report), no LibTorch ----
# Both servers: Boost.Beast (header-only; docs/SERVING.md says why not cpp-httplib). cpp-httplib
# stays as the HTTP client of the tests and of `bench --serve`.
find_package(Boost 1.74 REQUIRED)
find_package(Threads REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
pkg_check_modules(SQLITE3 REQUIRED IMPORTED_TARGET sqlite3)
# Web pages compiled into the binary: codetalker_embed(OUT FUNCTION name=path ...) generates OUT
# defining codetalker::serve::FUNCTION() (src/serve/assets.h).
function(codetalker_embed out function)
  set(paths "")
  foreach(entry ${ARGN})
    string(REGEX REPLACE "^[^=]*=" "" path "${entry}")
    list(APPEND paths "${path}")
  endforeach()
  string(REPLACE ";" "|" arg "${ARGN}")
  add_custom_command(OUTPUT ${out}
    COMMAND ${CMAKE_COMMAND} -DOUT=${out} -DFUNCTION=${function} "-DFILES=${arg}"
            -P ${PROJECT_SOURCE_DIR}/cmake/embed_files.cmake
    DEPENDS ${paths} ${PROJECT_SOURCE_DIR}/cmake/embed_files.cmake
    COMMENT "Embedding ${function}" VERBATIM)
  set_source_files_properties(${out} PROPERTIES OBJECT_DEPENDS "${paths}")  # .incbin'd bytes
endfunction()
file(GLOB CODETALKER_WEB_STUDY CONFIGURE_DEPENDS web/study/*)
set(CODETALKER_WEB_STUDY_ENTRIES "")
foreach(f ${CODETALKER_WEB_STUDY})
  get_filename_component(name "${f}" NAME)
  list(APPEND CODETALKER_WEB_STUDY_ENTRIES "${name}=${f}")
endforeach()
set(CODETALKER_WEB_STUDY_CPP ${PROJECT_BINARY_DIR}/generated/study_assets.cpp)
codetalker_embed(${CODETALKER_WEB_STUDY_CPP} embedded_files ${CODETALKER_WEB_STUDY_ENTRIES})
file(GLOB CODETALKER_SERVE_SOURCES CONFIGURE_DEPENDS src/serve/*.cpp)
add_library(codetalker_serve STATIC ${CODETALKER_SERVE_SOURCES} ${CODETALKER_WEB_STUDY_CPP})
target_include_directories(codetalker_serve PUBLIC include PRIVATE src src/serve)
target_compile_options(codetalker_serve PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(codetalker_serve PUBLIC codetalker_io codetalker_render
  PRIVATE Boost::headers Threads::Threads PkgConfig::SQLITE3 yaml-cpp nlohmann_json::nlohmann_json)

# ---- codetalker: models, training, inference (LibTorch) ----
if(CODETALKER_WITH_TORCH)
  find_package(Torch REQUIRED)
  file(GLOB CODETALKER_SOURCES CONFIGURE_DEPENDS
    src/nn/*.cpp src/models/*.cpp src/train/*.cpp src/infer/*.cpp src/runtime/*.cpp src/experiments/*.cpp)
  add_library(codetalker STATIC ${CODETALKER_SOURCES})
  target_include_directories(codetalker PUBLIC include PRIVATE src)
  target_compile_options(codetalker PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(codetalker PUBLIC codetalker_io ${TORCH_LIBRARIES} ${CMAKE_DL_LIBS}
    PRIVATE nlohmann_json::nlohmann_json ZLIB::ZLIB PkgConfig::XXHASH)
  target_precompile_headers(codetalker PRIVATE src/torch_pch.h)
  # Executables reusing the library's precompiled header must compile with its flags: -fPIC
  # (CMake would give them -fPIE, which makes GCC ignore the header and take ~14 s a file).
  function(codetalker_reuse_pch target)
    set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE OFF)
    target_compile_options(${target} PRIVATE -fPIC)
    target_precompile_headers(${target} REUSE_FROM codetalker)
  endfunction()
  # The cached engine mode's matrix-vector kernels and their two-thread split: no LibTorch
  # headers, so no precompiled header.
  set_source_files_properties(src/infer/gemv.cpp PROPERTIES SKIP_PRECOMPILE_HEADERS ON)

  # ---- codetalker_export: glTF 2.0 (.glb) export, PCA morph targets (LibTorch inside, none in its header) ----
  file(GLOB CODETALKER_EXPORT_SOURCES CONFIGURE_DEPENDS src/export/*.cpp)
  add_library(codetalker_export STATIC ${CODETALKER_EXPORT_SOURCES})
  target_include_directories(codetalker_export PUBLIC include PRIVATE src)
  target_compile_options(codetalker_export PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(codetalker_export PUBLIC codetalker_io codetalker_retarget
    PRIVATE codetalker codetalker_render nlohmann_json::nlohmann_json)
  codetalker_reuse_pch(codetalker_export)

  # `codetalker serve`: the HTTP animation server over the public API (no LibTorch headers).
  file(GLOB CODETALKER_SERVER_SOURCES CONFIGURE_DEPENDS src/serve/animation/*.cpp)
  # The viewer page (web/viewer) and three.js from npm (web/viewer/node_modules, scripts/setup.sh).
  set(THREE_DIR ${PROJECT_SOURCE_DIR}/web/viewer/node_modules/three)
  set(CODETALKER_VIEWER_ENTRIES "")
  if(EXISTS ${THREE_DIR}/build/three.module.js)
    file(GLOB CODETALKER_VIEWER_FILES CONFIGURE_DEPENDS web/viewer/*.html web/viewer/*.js web/viewer/*.css web/viewer/*.svg)
    foreach(f ${CODETALKER_VIEWER_FILES})
      get_filename_component(name "${f}" NAME)
      list(APPEND CODETALKER_VIEWER_ENTRIES "${name}=${f}")
    endforeach()
    foreach(rel build/three.module.js build/three.core.js examples/jsm/loaders/GLTFLoader.js
                examples/jsm/utils/BufferGeometryUtils.js examples/jsm/utils/SkeletonUtils.js
                examples/jsm/controls/OrbitControls.js)
      string(REGEX REPLACE "^build/" "three/" name "${rel}")
      string(REGEX REPLACE "^examples/jsm/" "three/addons/" name "${name}")
      list(APPEND CODETALKER_VIEWER_ENTRIES "${name}=${THREE_DIR}/${rel}")
    endforeach()
  else()
    message(WARNING "three.js not found in web/viewer/node_modules (run scripts/setup.sh): `codetalker serve` is built without its web viewer")
  endif()
  set(CODETALKER_VIEWER_CPP ${PROJECT_BINARY_DIR}/generated/viewer_assets.cpp)
  codetalker_embed(${CODETALKER_VIEWER_CPP} viewer_files ${CODETALKER_VIEWER_ENTRIES})
  add_library(codetalker_server STATIC ${CODETALKER_SERVER_SOURCES} ${CODETALKER_VIEWER_CPP})
  target_include_directories(codetalker_server PUBLIC include PRIVATE src src/serve)
  target_compile_options(codetalker_server PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(codetalker_server PUBLIC codetalker codetalker_export codetalker_serve codetalker_render
    codetalker_character PRIVATE PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)

  # The landmark picker's fits (src/serve/animation/retarget_routes.cpp).
  target_link_libraries(codetalker_server PRIVATE codetalker_retarget)
  file(GLOB CODETALKER_CLI_SOURCES CONFIGURE_DEPENDS apps/codetalker/*.cpp)
  add_executable(codetalker_cli ${CODETALKER_CLI_SOURCES})
  set_target_properties(codetalker_cli PROPERTIES OUTPUT_NAME codetalker)
  target_compile_options(codetalker_cli PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(codetalker_cli PRIVATE codetalker_server codetalker_export codetalker codetalker_render codetalker_serve
    codetalker_character codetalker_retarget codetalker_rig nlohmann_json::nlohmann_json)
  codetalker_reuse_pch(codetalker_cli)

  include(cmake/shared_library.cmake)  # libcodetalker.so (C API) and examples/c
  include(cmake/install.cmake)         # cmake --install: library, headers, package files, CLI, bundled model; cpack -G DEB
  add_subdirectory(python)  # the Python package: build/python/codetalker/ (pip: pyproject.toml)
endif()

if(CODETALKER_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
