# CPACK_POST_BUILD_SCRIPTS of the .deb (cmake/install.cmake): CPack's DEB generator writes
# postinst/postrm running ldconfig for any library under /usr/lib, and a package with a postrm
# stays in dpkg's "rc" state after `apt remove`. The package's `triggers` file (activate-noawait
# ldconfig) does that work, so the scripts are taken out and the package rebuilt.
foreach(deb IN LISTS CPACK_PACKAGE_FILES)
  if(NOT deb MATCHES "\\.deb$")
    continue()
  endif()
  set(tree "${deb}.tree")
  file(REMOVE_RECURSE "${tree}")
  execute_process(COMMAND dpkg-deb -R "${deb}" "${tree}" COMMAND_ERROR_IS_FATAL ANY)
  file(REMOVE "${tree}/DEBIAN/postinst" "${tree}/DEBIAN/postrm")
  # md5sums of the files are unchanged; only the control archive loses the two scripts.
  execute_process(COMMAND dpkg-deb --root-owner-group -Zgzip -b "${tree}" "${deb}"
                  OUTPUT_QUIET COMMAND_ERROR_IS_FATAL ANY)
  file(REMOVE_RECURSE "${tree}")
endforeach()
