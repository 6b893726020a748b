# cmake --install build --prefix P: the shared library, the public headers, a CMake package
# (find_package(codetalker) → codetalker::codetalker), codetalker.pc, the CLI and the bundled
# model under P/share/codetalker (where the installed CLI looks: apps/codetalker/checkout.cpp).
include(CMakePackageConfigHelpers)

install(TARGETS codetalker_shared EXPORT codetalkerTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/include/codetalker DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS codetalker_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

set(CODETALKER_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/codetalker)
install(EXPORT codetalkerTargets NAMESPACE codetalker:: FILE codetalkerTargets.cmake
  DESTINATION ${CODETALKER_CMAKE_DIR})
file(WRITE ${PROJECT_BINARY_DIR}/generated/codetalkerConfig.cmake
  "# codetalker: imported target codetalker::codetalker (libcodetalker.so, C and C++ API)\n"
  "include(\"\${CMAKE_CURRENT_LIST_DIR}/codetalkerTargets.cmake\")\n")
write_basic_package_version_file(${PROJECT_BINARY_DIR}/generated/codetalkerConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/generated/codetalkerConfig.cmake
              ${PROJECT_BINARY_DIR}/generated/codetalkerConfigVersion.cmake
  DESTINATION ${CODETALKER_CMAKE_DIR})

# pkg-config, relocatable: the prefix is found from the .pc file's own folder.
string(REGEX REPLACE "[^/]+" ".." CODETALKER_PC_UP "${CMAKE_INSTALL_LIBDIR}/pkgconfig")
configure_file(${PROJECT_SOURCE_DIR}/cmake/codetalker.pc.in ${PROJECT_BINARY_DIR}/generated/codetalker.pc @ONLY)
install(FILES ${PROJECT_BINARY_DIR}/generated/codetalker.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

# The bundled model and every config (the CLI's demo and ablate find them here).
set(CODETALKER_SHARE ${CMAKE_INSTALL_DATADIR}/codetalker)
install(FILES ${PROJECT_SOURCE_DIR}/models/synth_stage1.pth.tar ${PROJECT_SOURCE_DIR}/models/synth_stage2.pth.tar
              ${PROJECT_SOURCE_DIR}/models/synth_face.ply ${PROJECT_SOURCE_DIR}/models/README.md
  DESTINATION ${CODETALKER_SHARE}/models)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/config DESTINATION ${CODETALKER_SHARE})
