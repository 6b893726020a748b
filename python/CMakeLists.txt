# The Python package `codetalker` (pybind11, Debian pybind11-dev) over the public C++ API,
# laid out in build/python/codetalker/ for Debian's /usr/bin/python3:
#   PYTHONPATH=build/python /usr/bin/python3 -c "import codetalker"
# codetalker/__init__.py (the Python part: bundled_files(), Animator.bundled(), docs),
# __init__.pyi and py.typed (type stubs, PEP 561) beside the compiled _codetalker*.so, and
# data/ linking the checkout's models/ and config/ (a wheel copies them: pyproject.toml,
# python/build_backend.py). The interpreter is pinned (not the first python3 on PATH): the
# module's ABI is its.
set(PYTHON_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter the module is built for")
find_package(pybind11 CONFIG REQUIRED)

set(CODETALKER_PYTHON_PACKAGE ${PROJECT_BINARY_DIR}/python/codetalker)
set(CODETALKER_PYTHON_FILES __init__.py __init__.pyi _types.py py.typed)

# No link-time optimisation (pybind11 adds it to Release modules by default): one translation
# unit gains nothing, and GCC warns about its serial LTRANS jobs.
set(CMAKE_INTERPROCEDURAL_OPTIMIZATION OFF)
pybind11_add_module(codetalker_python MODULE codetalker_module.cpp characters_module.cpp)
set_target_properties(codetalker_python PROPERTIES
  OUTPUT_NAME _codetalker
  LIBRARY_OUTPUT_DIRECTORY ${CODETALKER_PYTHON_PACKAGE})
target_compile_options(codetalker_python PRIVATE ${CODETALKER_WARNINGS})
# The static libraries are position-independent (top-level CMAKE_POSITION_INDEPENDENT_CODE):
# the module holds the library itself and needs only Debian's shared libraries at run time.
target_link_libraries(codetalker_python PRIVATE codetalker_export codetalker codetalker_retarget codetalker_rig codetalker_io)

# Earlier builds made the module build/python/codetalker*.so, which the package now replaces.
file(GLOB stale_module ${PROJECT_BINARY_DIR}/python/codetalker.*.so)
if(stale_module)
  file(REMOVE ${stale_module})
endif()
foreach(f ${CODETALKER_PYTHON_FILES})
  configure_file(codetalker/${f} ${CODETALKER_PYTHON_PACKAGE}/${f} COPYONLY)
endforeach()
file(MAKE_DIRECTORY ${CODETALKER_PYTHON_PACKAGE}/data)
foreach(d models config)
  file(CREATE_LINK ${PROJECT_SOURCE_DIR}/${d} ${CODETALKER_PYTHON_PACKAGE}/data/${d} SYMBOLIC)
endforeach()

# cmake --install: where Debian's python3 finds it under a prefix (/usr/local: on its path);
# its bundled_files() are PREFIX/share/codetalker (cmake/install.cmake). Component "python":
# the .deb leaves it out (pip installs the package with its data; cmake/install.cmake).
set(CODETALKER_PYTHON_DEST lib/python3/dist-packages/codetalker)
install(TARGETS codetalker_python LIBRARY DESTINATION ${CODETALKER_PYTHON_DEST} COMPONENT python)
list(TRANSFORM CODETALKER_PYTHON_FILES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/codetalker/ OUTPUT_VARIABLE files)
install(FILES ${files} DESTINATION ${CODETALKER_PYTHON_DEST} COMPONENT python)
