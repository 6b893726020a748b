find_package(GTest REQUIRED)
include(GoogleTest)

# Where the read-only reference material lives (tests skip when it is absent).
set(CODETALKER_SHARED_DIR "${PROJECT_SOURCE_DIR}/../shared" CACHE PATH "shared/ reference folder")

add_library(codetalker_test_support STATIC support/test_support.cpp support/raw_http.cpp)
target_include_directories(codetalker_test_support PUBLIC support)
target_link_libraries(codetalker_test_support PUBLIC codetalker_io GTest::gtest nlohmann_json::nlohmann_json)
target_compile_definitions(codetalker_test_support PRIVATE
  CODETALKER_SHARED_DIR="${CODETALKER_SHARED_DIR}"
  CODETALKER_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  CODETALKER_BINARY_DIR="${PROJECT_BINARY_DIR}")
# Paths live in this one file, not in every test's flags: ccache then reuses the
# other test objects across checkouts (CI builds in a fresh clone).
if(TARGET codetalker_cli)
  target_compile_definitions(codetalker_test_support PRIVATE CODETALKER_CLI_PATH="$<TARGET_FILE:codetalker_cli>")
else()
  target_compile_definitions(codetalker_test_support PRIVATE CODETALKER_CLI_PATH="")
endif()

# Format and data tests: no LibTorch, quick to build.
file(GLOB TEST_IO_SOURCES CONFIGURE_DEPENDS io/*.cpp data/*.cpp eval/*.cpp)
add_executable(test_io ${TEST_IO_SOURCES})
target_compile_options(test_io PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(test_io PRIVATE codetalker_io codetalker_test_support GTest::gtest_main)
gtest_discover_tests(test_io DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

# Rendering and video tests (EGL + FFmpeg; no LibTorch).
file(GLOB TEST_RENDER_SOURCES CONFIGURE_DEPENDS render/*.cpp)
add_executable(test_render ${TEST_RENDER_SOURCES})
target_compile_options(test_render PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(test_render PRIVATE codetalker_render codetalker_test_support GTest::gtest_main)
gtest_discover_tests(test_render DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

# Characters and retargeting: scene reader, geometry, fits (no LibTorch); the CLI's
# retarget fit/apply when it is built.
file(GLOB TEST_RETARGET_SOURCES CONFIGURE_DEPENDS retarget/*.cpp)
add_executable(test_retarget ${TEST_RETARGET_SOURCES})
target_compile_options(test_retarget PRIVATE ${CODETALKER_WARNINGS})
target_include_directories(test_retarget PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(test_retarget PRIVATE codetalker_retarget codetalker_test_support GTest::gtest_main
  meshoptimizer::meshoptimizer draco::draco nlohmann_json::nlohmann_json)
if(TARGET codetalker_cli)
  add_dependencies(test_retarget codetalker_cli)
endif()
gtest_discover_tests(test_retarget DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

# Blendshape rigs: the solver, ARKit names, weights files (no LibTorch); the CLI's rig solve
# when it is built.
file(GLOB TEST_RIG_SOURCES CONFIGURE_DEPENDS rig/*.cpp)
add_executable(test_rig ${TEST_RIG_SOURCES})
target_compile_options(test_rig PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(test_rig PRIVATE codetalker_rig codetalker_retarget codetalker_test_support GTest::gtest_main
  Eigen3::Eigen nlohmann_json::nlohmann_json)
if(TARGET codetalker_cli)
  add_dependencies(test_rig codetalker_cli)
endif()
gtest_discover_tests(test_rig DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

# A user's character: the fit cached beside the mesh, retarget + rig solve (no LibTorch).
file(GLOB TEST_CHARACTER_SOURCES CONFIGURE_DEPENDS character/*.cpp)
add_executable(test_character ${TEST_CHARACTER_SOURCES})
target_compile_options(test_character PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(test_character PRIVATE codetalker_character codetalker_test_support GTest::gtest_main)
gtest_discover_tests(test_character DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

# User study: statistics, store, HTTP server over loopback (no LibTorch), and
# the end-to-end browser test (headless Chromium + playwright-core).
file(GLOB TEST_SERVE_SOURCES CONFIGURE_DEPENDS serve/*.cpp)
add_executable(test_serve ${TEST_SERVE_SOURCES})
target_compile_options(test_serve PRIVATE ${CODETALKER_WARNINGS})
target_link_libraries(test_serve PRIVATE codetalker_serve codetalker_test_support GTest::gtest_main
  PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
if(CODETALKER_WITH_TORCH)
  add_dependencies(test_serve codetalker_cli)
  # Fails loudly when chromium or tests/browser/node_modules are missing,
  # unless CODETALKER_SKIP_BROWSER_TEST=1 (then it skips with a message).
  add_test(NAME study_browser
    COMMAND node ${CMAKE_CURRENT_SOURCE_DIR}/browser/study_e2e.mjs
            --cli $<TARGET_FILE:codetalker_cli> --work ${PROJECT_BINARY_DIR}/study_browser
            --mesh ${PROJECT_SOURCE_DIR}/models/synth_face.ply
            --facecap ${CODETALKER_SHARED_DIR}/data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb)
  set_tests_properties(study_browser PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
  # The web viewer of `codetalker serve`: a .glb played in sync with its audio, the fake
  # microphone's recording animated, a character (the facecap rig scene) played (headless
  # Chromium, WebGL through SwiftShader).
  add_test(NAME viewer_browser
    COMMAND node ${CMAKE_CURRENT_SOURCE_DIR}/browser/viewer_e2e.mjs
            --cli $<TARGET_FILE:codetalker_cli> --work ${PROJECT_BINARY_DIR}/viewer_browser
            --mesh ${PROJECT_SOURCE_DIR}/models/synth_face.ply
            --facecap ${CODETALKER_SHARED_DIR}/data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb)
  set_tests_properties(viewer_browser PROPERTIES TIMEOUT 400 SKIP_RETURN_CODE 77)
  # The landmark picker (/retarget): clicks on the template and the facecap rig record the
  # vertices clicked, the fit runs on the server, the downloads work with `codetalker retarget`.
  add_test(NAME retarget_browser
    COMMAND node ${CMAKE_CURRENT_SOURCE_DIR}/browser/retarget_e2e.mjs
            --cli $<TARGET_FILE:codetalker_cli> --work ${PROJECT_BINARY_DIR}/retarget_browser
            --source ${PROJECT_SOURCE_DIR}/models/synth_face.ply
            --target ${CODETALKER_SHARED_DIR}/data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb
            --flame ${CODETALKER_SHARED_DIR}/data/TimoBolkart+voca/template/FLAME_sample.ply)
  set_tests_properties(retarget_browser PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
endif()
gtest_discover_tests(test_serve DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

if(CODETALKER_WITH_TORCH)
  # `codetalker serve`'s library over loopback with the bundled model.
  file(GLOB TEST_SERVER_SOURCES CONFIGURE_DEPENDS server/*.cpp)
  add_executable(test_server ${TEST_SERVER_SOURCES})
  target_compile_options(test_server PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(test_server PRIVATE codetalker_server codetalker_render codetalker_test_support
    GTest::gtest_main PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
  target_include_directories(test_server PRIVATE ${PROJECT_SOURCE_DIR}/src/serve)  # the picker's routes alone
  gtest_discover_tests(test_server DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

  # docs/examples/nginx-codetalker.conf in front of `codetalker serve` (docs/SERVING.md,
  # "Behind a reverse proxy"): nginx-light from scripts/setup.sh; skipped (77) without nginx.
  add_test(NAME serve_nginx
    COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/server/test_nginx.sh $<TARGET_FILE:codetalker_cli>
            ${PROJECT_SOURCE_DIR}/docs/examples/nginx-codetalker.conf ${PROJECT_BINARY_DIR}/test-tmp)
  set_tests_properties(serve_nginx PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)

  file(GLOB TEST_MODEL_SOURCES CONFIGURE_DEPENDS models/*.cpp train/*.cpp cli/*.cpp)
  if(TEST_MODEL_SOURCES)
    add_executable(test_models ${TEST_MODEL_SOURCES} support/runtime_threads.cpp)
    target_compile_options(test_models PRIVATE ${CODETALKER_WARNINGS})
    target_link_libraries(test_models PRIVATE codetalker codetalker_render codetalker_test_support GTest::gtest_main)
    target_include_directories(test_models PRIVATE ${PROJECT_SOURCE_DIR}/src)  # internal kernels (gemv)
    codetalker_reuse_pch(test_models)
    add_dependencies(test_models codetalker_cli)
    gtest_discover_tests(test_models DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 900)
  endif()
endif()

if(TARGET codetalker_export)
  # glTF export: the .glb parsed back and every frame rebuilt; the CLI's export.
  file(GLOB TEST_EXPORT_SOURCES CONFIGURE_DEPENDS export/*.cpp)
  add_executable(test_export ${TEST_EXPORT_SOURCES})
  target_compile_options(test_export PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(test_export PRIVATE codetalker_export codetalker_test_support GTest::gtest_main
    nlohmann_json::nlohmann_json)
  add_dependencies(test_export codetalker_cli)
  gtest_discover_tests(test_export DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
  # The Khronos glTF validator (npm gltf-validator, tests/gltf) on the .glb files of
  # `codetalker demo` and `codetalker export`, and (with the shared facecap rig) of
  # `retarget apply` and `rig solve`: 0 errors. Fails loudly when node or
  # tests/gltf/node_modules is missing, unless CODETALKER_SKIP_GLTF_VALIDATOR=1 (skip, 77).
  add_test(NAME gltf_validator
    COMMAND node ${CMAKE_CURRENT_SOURCE_DIR}/gltf/validate.mjs
            --cli $<TARGET_FILE:codetalker_cli> --work ${PROJECT_BINARY_DIR}/gltf_validator
            --mesh ${PROJECT_SOURCE_DIR}/models/synth_face.ply
            --facecap ${CODETALKER_SHARED_DIR}/data/ddcat-ai+open-ai-canvas/web/public/canvas/models/facecap.glb)
  set_tests_properties(gltf_validator PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
endif()

# The documentation names only what exists: repository paths, sections, and (with the CLI)
# commands and the flags of their --help (scripts/check_docs.py).
find_program(CODETALKER_PYTHON3 python3)
if(CODETALKER_PYTHON3)
  if(TARGET codetalker_cli)
    add_test(NAME docs_check COMMAND ${CODETALKER_PYTHON3} ${PROJECT_SOURCE_DIR}/scripts/check_docs.py
                                     --root ${PROJECT_SOURCE_DIR} --cli $<TARGET_FILE:codetalker_cli>)
    # The checker itself: each kind of stale reference in tests/docs/stale.md found, no false alarm.
    add_test(NAME docs_check_selftest COMMAND ${CODETALKER_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/docs/test_check_docs.py
                                              ${PROJECT_SOURCE_DIR} $<TARGET_FILE:codetalker_cli>)
    set_tests_properties(docs_check_selftest PROPERTIES TIMEOUT 120)
  else()
    add_test(NAME docs_check COMMAND ${CODETALKER_PYTHON3} ${PROJECT_SOURCE_DIR}/scripts/check_docs.py
                                     --root ${PROJECT_SOURCE_DIR})
  endif()
  set_tests_properties(docs_check PROPERTIES TIMEOUT 120)
endif()

if(TARGET codetalker_shared)
  # The C API through libcodetalker.so only (its C++ symbols included): the example against
  # the golden predictions and `codetalker predict`, C vs C++ frames, offline and streaming.
  add_executable(test_capi capi/test_capi.cpp)
  target_compile_options(test_capi PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(test_capi PRIVATE codetalker_shared codetalker_test_support GTest::gtest_main)
  add_dependencies(test_capi codetalker_cli ct_animate_c)
  gtest_discover_tests(test_capi DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

  # Retargets and rigs through the C API against the C++ classes (linked statically for the
  # reference numbers; the .so's copies are hidden by its version script).
  add_executable(test_capi_characters capi/test_capi_characters.cpp)
  target_compile_options(test_capi_characters PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(test_capi_characters PRIVATE codetalker_shared codetalker_rig codetalker_retarget
    codetalker_test_support GTest::gtest_main)
  gtest_discover_tests(test_capi_characters DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

  # Every error path, from C (exit 77 = skipped: no shared/golden).
  add_executable(test_capi_errors capi/test_capi_errors.c)
  set_target_properties(test_capi_errors PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  target_compile_options(test_capi_errors PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(test_capi_errors PRIVATE codetalker_shared Threads::Threads)
  add_test(NAME capi_errors COMMAND test_capi_errors ${CODETALKER_SHARED_DIR} ${PROJECT_BINARY_DIR}/test-tmp
                                    ${PROJECT_SOURCE_DIR})
  set_tests_properties(capi_errors PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)

  # cmake --install into build/test-tmp, then the C example built against the installed tree
  # (find_package and pkg-config) and the installed CLI's demo run from outside the checkout.
  add_test(NAME capi_install
    COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/capi/test_install.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR}
            ${CMAKE_COMMAND} ${CMAKE_C_COMPILER})
  set_tests_properties(capi_install PROPERTIES TIMEOUT 600)
endif()

# The Python module (python/): tests/python/test_module.py, one CTest entry per unittest
# class, run by the interpreter the module is built for (Debian's /usr/bin/python3).
if(TARGET codetalker_python)
  # python.CLASS for each unittest class of tests/python/SCRIPT; ARGN: the classes, then
  # optionally ENV followed by more VAR=VALUE settings.
  function(codetalker_python_tests script timeout)
    cmake_parse_arguments(PARSE_ARGV 2 arg "" "" "ENV")
    set(env PYTHONPATH=${PROJECT_BINARY_DIR}/python CODETALKER_SHARED_DEFAULT=${CODETALKER_SHARED_DIR}
            CODETALKER_SOURCE_DIR=${PROJECT_SOURCE_DIR} ${arg_ENV})
    foreach(cls ${arg_UNPARSED_ARGUMENTS})
      add_test(NAME python.${cls} COMMAND ${PYTHON_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/python/${script} -v ${cls})
      set_tests_properties(python.${cls} PROPERTIES TIMEOUT ${timeout} ENVIRONMENT "${env}"
        SKIP_REGULAR_EXPRESSION "skipped 'shared/ material absent")
    endforeach()
  endfunction()
  codetalker_python_tests(test_module.py 600 Golden Streaming Threads Errors Interrupt Export Files Bundled TemplatePickle)
  # Retarget and Rig (test_characters.py) against the C++ classes' outputs, which
  # write_character_fixtures makes with the C++ tests' support.
  add_executable(write_character_fixtures python/write_character_fixtures.cpp)
  target_compile_options(write_character_fixtures PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(write_character_fixtures PRIVATE codetalker_rig codetalker_retarget codetalker_test_support)
  codetalker_python_tests(test_characters.py 300 Retarget Rig
    ENV CODETALKER_CHARACTER_FIXTURES=$<TARGET_FILE:write_character_fixtures>)
endif()

add_subdirectory(packaging)  # the wheel and the .deb (tests/packaging/)

option(CODETALKER_FUZZ "Build libFuzzer targets" OFF)
# The fuzz targets' entry points replay their seed corpus and every past finding
# (fuzz/regressions/<target>/) in the normal build: one ctest per target.
file(GLOB FUZZ_SOURCES CONFIGURE_DEPENDS fuzz/fuzz_*.cpp)
foreach(src ${FUZZ_SOURCES})
  if(CODETALKER_FUZZ)
    break()  # the instrumented build runs them under libFuzzer instead (scripts/fuzz.sh)
  endif()
  get_filename_component(name ${src} NAME_WE)
  string(REPLACE "fuzz_" "" corpus ${name})
  add_executable(${name}_replay ${src} fuzz/replay_main.cpp)
  target_compile_options(${name}_replay PRIVATE ${CODETALKER_WARNINGS})
  target_link_libraries(${name}_replay PRIVATE codetalker_io)
  set(inputs "")
  foreach(dir seeds regressions)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/${dir}/${corpus})
      list(APPEND inputs ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/${dir}/${corpus})
    endif()
  endforeach()
  if(inputs)
    # Bounded like an attacker's file must be: 4 GiB of address space, 120 s.
    add_test(NAME fuzz_replay.${corpus}
             COMMAND sh -c "ulimit -v 4194304 && exec \"$0\" \"$@\"" $<TARGET_FILE:${name}_replay> ${inputs})
    set_tests_properties(fuzz_replay.${corpus} PROPERTIES TIMEOUT 120)
  endif()
endforeach()

# libFuzzer targets (clang only): cmake -DCODETALKER_FUZZ=ON -DCMAKE_CXX_COMPILER=clang++
if(CODETALKER_FUZZ)
  # Instrument the parsers themselves (coverage feedback + ASan/UBSan), not just the harnesses.
  target_compile_options(codetalker_io PRIVATE -g -fsanitize=fuzzer-no-link,address,undefined)
  # Lets the checkpoint reader skip zip CRCs so mutations reach data.pkl (never in normal builds).
  target_compile_definitions(codetalker_io PRIVATE FUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION)
  target_link_options(codetalker_io INTERFACE -fsanitize=address,undefined)
  foreach(src ${FUZZ_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(${name} PRIVATE codetalker_io)
  endforeach()
endif()
