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

add_library(sphkortewegplugin MODULE
  sphkortewegplugin.cpp
  pair_sph_korteweg.cpp
  fix_shear_forcing.cpp)
target_include_directories(sphkortewegplugin PRIVATE "${LAMMPS_HEADER_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}")
target_compile_definitions(sphkortewegplugin PRIVATE LAMMPS_SMALLBIG LAMMPS_LIB_MPI
  SPHK_LAMMPS_VERSION="22 Jul 2025")
target_compile_options(sphkortewegplugin PRIVATE -O3 -Wall -Wextra -Wno-unused-parameter)
# LAMMPS symbols resolve at load time from the lmp executable or from liblammps.so,
# which the Python module opens with RTLD_GLOBAL.
set_target_properties(sphkortewegplugin PROPERTIES PREFIX "" SUFFIX ".so"
  OUTPUT_NAME "sphkortewegplugin")

install(TARGETS sphkortewegplugin LIBRARY DESTINATION pyworkflow/_plugin)
