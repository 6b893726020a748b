# libcodetalker.so: the C API (src/capi) over the static libraries, exporting only the C
# API and the public C++ API (src/capi/exports.map), and the C example linked to it.
# Included from the top CMakeLists.txt when LibTorch is on.
file(GLOB CODETALKER_CAPI_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/capi/*.cpp)
set(CODETALKER_EXPORTS_MAP ${PROJECT_SOURCE_DIR}/src/capi/exports.map)
add_library(codetalker_shared SHARED ${CODETALKER_CAPI_SOURCES})
set_target_properties(codetalker_shared PROPERTIES
  OUTPUT_NAME codetalker
  EXPORT_NAME codetalker
  LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/lib
  VERSION ${PROJECT_VERSION}
  SOVERSION ${PROJECT_VERSION_MAJOR}
  LINK_DEPENDS ${CODETALKER_EXPORTS_MAP})
target_include_directories(codetalker_shared PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_options(codetalker_shared PRIVATE ${CODETALKER_WARNINGS})
# PRIVATE: the static libraries go inside the .so; its users need only the .so.
target_link_libraries(codetalker_shared PRIVATE codetalker codetalker_retarget codetalker_rig)
target_link_options(codetalker_shared PRIVATE -Wl,--version-script=${CODETALKER_EXPORTS_MAP} -Wl,--no-undefined)
add_library(codetalker::codetalker ALIAS codetalker_shared)

add_subdirectory(${PROJECT_SOURCE_DIR}/examples/c ${PROJECT_BINARY_DIR}/examples/c)
set_target_properties(ct_animate_c PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/examples)
target_compile_options(ct_animate_c PRIVATE ${CODETALKER_WARNINGS})
