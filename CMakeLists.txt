cmake_minimum_required(VERSION 3.18)
project(qcar LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(QCAR_BUILD_TESTS "Build the C++ ctest tests" ON)
option(QCAR_BUILD_PYTHON "Build the pybind11 module qcar._core" ON)

set(_qcar_missing "On Debian/Ubuntu: apt-get update && apt-get install -y libsundials-dev libeigen3-dev (or run tools/ensure-system-deps.sh)")
find_package(Eigen3 3.3 NO_MODULE)
if(NOT Eigen3_FOUND)
  message(FATAL_ERROR "qcar needs Eigen 3.3+. ${_qcar_missing}")
endif()
find_package(SUNDIALS 6 COMPONENTS cvode nvecserial)
if(NOT SUNDIALS_FOUND)
  message(FATAL_ERROR "qcar needs SUNDIALS 6 (cvode, nvecserial). ${_qcar_missing}")
endif()
find_package(Threads REQUIRED)

add_library(qcar_core STATIC
  cpp/src/characteristic.cpp
  cpp/src/kinematics.cpp
  cpp/src/road.cpp
  cpp/src/plant.cpp
  cpp/src/controllers.cpp
  cpp/src/friction.cpp
  cpp/src/steppers.cpp
  cpp/src/cvode_stepper.cpp
  cpp/src/simulation.cpp
  cpp/src/batch.cpp
  cpp/src/mu_upper.cpp
  cpp/src/mu_lmi.cpp
)
target_include_directories(qcar_core PUBLIC cpp/include)
target_link_libraries(qcar_core PUBLIC Eigen3::Eigen SUNDIALS::cvode_shared SUNDIALS::nvecserial_shared
  SUNDIALS::sunlinsoldense_shared SUNDIALS::sunmatrixdense_shared Threads::Threads)
# errno is never read: lets the compiler inline sqrt (8 % fewer instructions per step, callgrind)
target_compile_options(qcar_core PRIVATE -Wall -Wextra -fno-math-errno)
# complex products and quotients without C99 Annex G's NaN + jNaN recovery (the mu code checks
# finiteness itself; finite products are unchanged, quotients may differ in the last bit, and the
# bound is numpy's lambda_max anyway): the D-G LMI's Newton step 13 % faster
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-fcx-fortran-rules QCAR_HAVE_CX_FORTRAN_RULES)  # (GCC's; other compilers: without)
if(QCAR_HAVE_CX_FORTRAN_RULES)
  set_source_files_properties(cpp/src/mu_upper.cpp cpp/src/mu_lmi.cpp PROPERTIES COMPILE_OPTIONS -fcx-fortran-rules)
endif()

if(QCAR_BUILD_PYTHON)
  find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core cpp/bindings/module.cpp cpp/bindings/mu.cpp)
  target_link_libraries(_core PRIVATE qcar_core)
  if(SKBUILD)
    install(TARGETS _core DESTINATION qcar)
    # The rig as data (qcar.dbc for qcar hil, testrig.toml, examples) inside the wheel: a user
    # installs the wheel, not the checkout (qcar.rigdata finds either).
    install(DIRECTORY rig/ DESTINATION qcar/rig)
  endif()
endif()

if(QCAR_BUILD_TESTS)
  enable_testing()
  file(GLOB _qcar_tests CONFIGURE_DEPENDS cpp/tests/test_*.cpp)
  foreach(_src ${_qcar_tests})
    get_filename_component(_name ${_src} NAME_WE)
    add_executable(${_name} ${_src})
    target_link_libraries(${_name} PRIVATE qcar_core)
    add_test(NAME ${_name} COMMAND ${_name})
  endforeach()
endif()
