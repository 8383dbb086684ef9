# Builds the LAMMPS plugin library (pair sph/korteweg, fix shear/forcing) against the
# headers of the installed PyPI "lammps" wheel, with the "mpich" wheel's mpicxx.
# Normally driven by scikit-build-core through `pip install .` (see README).
cmake_minimum_required(VERSION 3.20)

# The compiler must be chosen before project(): take mpicxx from the Python
# environment that runs the build (the mpich wheel), unless CMAKE_CXX_COMPILER is
# given explicitly.  (The build front end exports CXX=g++, so CXX is not consulted.)
if(NOT CMAKE_CXX_COMPILER)
  if(NOT DEFINED Python_EXECUTABLE)
    find_program(Python_EXECUTABLE NAMES python3 python REQUIRED)
  endif()
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c "import sysconfig; print(sysconfig.get_path('scripts'))"
    OUTPUT_VARIABLE _pyscripts OUTPUT_STRIP_TRAILING_WHITESPACE)
  find_program(_mpicxx NAMES mpicxx HINTS "${_pyscripts}" NO_DEFAULT_PATH)
  if(NOT _mpicxx)
    message(FATAL_ERROR "mpicxx of the mpich wheel not found in ${_pyscripts}: pip install mpich")
  endif()
  set(CMAKE_CXX_COMPILER "${_mpicxx}")
endif()

project(sphkorteweg_plugin LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

if(NOT DEFINED Python_EXECUTABLE)
  find_program(Python_EXECUTABLE NAMES python3 python REQUIRED)
endif()
# locate the wheel without importing it (importing lammps needs libmpi loaded)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import importlib.util, os; s = importlib.util.find_spec('lammps'); print(os.path.join(list(s.submodule_search_locations)[0], 'include', 'lammps'))"
  OUTPUT_VARIABLE LAMMPS_HEADER_DIR OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0 OR NOT EXISTS "${LAMMPS_HEADER_DIR}/pair.h")
  message(FATAL_ERROR "headers of the lammps wheel not found (${LAMMPS_HEADER_DIR}): pip install 'lammps[mpi]==2025.7.22.4.0'")
endif()
message(STATUS "LAMMPS headers: ${LAMMPS_HEADER_DIR}")

# the LAMMPS version string of the installed wheel ("22 Jul 2025"), from the
# __version__ = YYYYMMDD of its Python module (read as text: importing lammps needs libmpi)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import importlib.util, os, re; s = importlib.util.find_spec('lammps'); t = open(os.path.join(list(s.submodule_search_locations)[0], '__init__.py')).read(); v = re.search(r'^__version__ *= *([0-9]{8})', t, re.M).group(1); m = 'Jan Feb Mar Apr May Jun Jul Aug Sep Oct Nov Dec'.split(); print(f'{int(v[6:])} {m[int(v[4:6]) - 1]} {v[:4]}')"
  OUTPUT_VARIABLE SPHK_LAMMPS_VERSION OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0 OR SPHK_LAMMPS_VERSION STREQUAL "")
  message(FATAL_ERROR "could not read the LAMMPS version of the installed lammps wheel")
endif()
message(STATUS "LAMMPS version of the wheel: ${SPHK_LAMMPS_VERSION}")
find_package(OpenMP REQUIRED COMPONENTS CXX)

add_library(sphkortewegplugin MODULE
  sphkortewegplugin.cpp
  pair_sph_korteweg.cpp
  pair_sph_korteweg_omp.cpp
  fix_shear_forcing.cpp)
target_include_directories(sphkortewegplugin PRIVATE "${LAMMPS_HEADER_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}")
target_compile_definitions(sphkortewegplugin PRIVATE LAMMPS_SMALLBIG LAMMPS_LIB_MPI
  "SPHK_LAMMPS_VERSION=\"${SPHK_LAMMPS_VERSION}\"")
# OpenMP for pair sph/korteweg/omp; at run time the symbols bind to the OpenMP
# runtime that liblammps already loaded (the wheel is built with OPENMP)
target_link_libraries(sphkortewegplugin PRIVATE OpenMP::OpenMP_CXX)
target_compile_options(sphkortewegplugin PRIVATE -O3 -Wall -Wextra -Wno-unused-parameter)
# LAMMPS symbols resolve at load time from the lmp executable or from liblammps.so,
# which the Python module opens with RTLD_GLOBAL.
set_target_properties(sphkortewegplugin PROPERTIES PREFIX "" SUFFIX ".so"
  OUTPUT_NAME "sphkortewegplugin")

install(TARGETS sphkortewegplugin LIBRARY DESTINATION pyworkflow/_plugin)

# The remapped-rate kernels of pyworkflow.fixedpos.flow (plain C ABI, no LAMMPS, no MPI calls),
# loaded by pyworkflow.runtime.native with ctypes.  Its name must not end in "plugin.so": LAMMPS
# auto-loads every such file of the plugin folder.
add_library(pwrates SHARED remap_rates.cpp)
target_compile_options(pwrates PRIVATE -O3 -Wall -Wextra -Wno-psabi)
set_target_properties(pwrates PROPERTIES OUTPUT_NAME "pwrates")
install(TARGETS pwrates LIBRARY DESTINATION pyworkflow/_plugin)
