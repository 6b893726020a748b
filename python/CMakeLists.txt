# The Python module `codetalker` (pybind11, Debian pybind11-dev) over the public C++ API,
# built as build/python/codetalker.cpython-*.so for Debian's /usr/bin/python3:
#   PYTHONPATH=build/python /usr/bin/python3 -c "import codetalker"
# The interpreter is pinned (not the first python3 on PATH): the module's ABI is its.
set(PYTHON_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter the module is built for")
find_package(pybind11 CONFIG REQUIRED)

# No link-time optimisation (pybind11 adds it to Release modules by default): one translation
# unit gains nothing, and GCC warns about its serial LTRANS jobs.
set(CMAKE_INTERPROCEDURAL_OPTIMIZATION OFF)
pybind11_add_module(codetalker_python MODULE codetalker_module.cpp)
set_target_properties(codetalker_python PROPERTIES
  OUTPUT_NAME codetalker
  LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/python)
target_compile_options(codetalker_python PRIVATE ${CODETALKER_WARNINGS})
# The static libraries are position-independent (top-level CMAKE_POSITION_INDEPENDENT_CODE).
target_link_libraries(codetalker_python PRIVATE codetalker codetalker_io)
# cmake --install: where Debian's python3 finds it under a prefix (/usr/local: on its path).
install(TARGETS codetalker_python LIBRARY DESTINATION lib/python3/dist-packages)
