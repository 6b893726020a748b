# Packaging (README: install): the wheel through pip into a venv outside the checkout, and the
# .deb from cpack, both from the finished build (nothing recompiled). One at a time: both run
# the build tool on this build folder (the backend's cmake --build, cpack's install step).
if(TARGET codetalker_python)
  add_test(NAME packaging_wheel
    COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/test_wheel.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR}
            ${PYTHON_EXECUTABLE} ${CODETALKER_SHARED_DIR})
  set_tests_properties(packaging_wheel PROPERTIES TIMEOUT 300 RESOURCE_LOCK codetalker_build_folder SKIP_RETURN_CODE 77)
endif()
find_program(CODETALKER_DPKG_DEB dpkg-deb)
find_program(CODETALKER_DPKG_SHLIBDEPS dpkg-shlibdeps)
if(TARGET codetalker_shared AND CODETALKER_DPKG_DEB AND CODETALKER_DPKG_SHLIBDEPS)
  add_test(NAME packaging_deb
    COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/test_deb.sh ${PROJECT_BINARY_DIR} ${CMAKE_CPACK_COMMAND} ${PROJECT_SOURCE_DIR})
  set_tests_properties(packaging_deb PROPERTIES TIMEOUT 300 RESOURCE_LOCK codetalker_build_folder)
endif()
