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
install(DIRECTORY ${PROJECT_SOURCE_DIR}/models/landmarks DESTINATION ${CODETALKER_SHARE}/models)  # retarget fit --landmarks
install(DIRECTORY ${PROJECT_SOURCE_DIR}/config DESTINATION ${CODETALKER_SHARE})

# ---- The Debian package: `cpack -G DEB --config build/CPackConfig.cmake -B DIR` writes
# DIR/codetalker_<version>_amd64.deb with everything above under /usr but the Python module
# (component "python"; pip installs it, with the model as package data: pyproject.toml).
# Depends: dpkg-shlibdeps' runtime libraries (LibTorch, FFmpeg, …), plus what is loaded
# without being linked: the Mesa EGL driver and the GL driver (rendering), the font cairo's
# labels use.
set(CPACK_PACKAGE_NAME codetalker)
set(CPACK_PACKAGE_VENDOR "codetalker")
set(CPACK_PACKAGE_CONTACT "codetalker maintainers <codetalker@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "speech-driven 3D facial animation (CodeTalker, CVPR 2023)")
set(CPACK_PACKAGE_DESCRIPTION "The codetalker CLI, libcodetalker (C and C++ API) with its headers, CMake package and pkg-config file, and the bundled demonstration model and configs in /usr/share/codetalker.")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_COMPONENTS_ALL Unspecified)  # every install() above; not "python"
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_COMPONENTS_GROUPING ALL_COMPONENTS_IN_ONE)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)  # codetalker_<version>_<arch>.deb
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
# The shlibs entry of libcodetalker.so.0 and the ldconfig trigger as control files, not
# maintainer scripts: CPack's postinst/postrm (ldconfig) would keep the package in dpkg's "rc"
# state after `apt remove`; cmake/deb_drop_scripts.cmake takes them out.
set(CODETALKER_DEB_CONTROL ${PROJECT_BINARY_DIR}/generated/deb)
file(WRITE ${CODETALKER_DEB_CONTROL}/shlibs
  "libcodetalker ${PROJECT_VERSION_MAJOR} codetalker (>= ${PROJECT_VERSION})\n")
file(WRITE ${CODETALKER_DEB_CONTROL}/triggers "activate-noawait ldconfig\n")
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA ${CODETALKER_DEB_CONTROL}/shlibs ${CODETALKER_DEB_CONTROL}/triggers)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
set(CPACK_POST_BUILD_SCRIPTS ${PROJECT_SOURCE_DIR}/cmake/deb_drop_scripts.cmake)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "libegl-mesa0, libgl1-mesa-dri, fonts-dejavu-core")
set(CPACK_STRIP_FILES ON)
include(CPack)
