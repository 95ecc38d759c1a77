cmake_minimum_required(VERSION 3.18)
project(qcar LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(QCAR_BUILD_TESTS "Build the C++ ctest tests" ON)
option(QCAR_BUILD_PYTHON "Build the pybind11 modules qcar._plant and qcar.robust._mu" ON)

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

# The plant: parameters, kinematics, strut, friction, tyre, actuator, sensors, steppers (CVODE),
# controllers, the simulation loop and the batch.
add_library(qcar_plant STATIC
  cpp/src/characteristic.cpp
  cpp/src/kinematics.cpp
  cpp/src/road.cpp
  cpp/src/plant.cpp
  cpp/src/controllers.cpp
  cpp/src/friction.cpp
  cpp/src/steppers.cpp
  cpp/src/steppers_avx2.cpp
  cpp/src/cvode_stepper.cpp
  cpp/src/simulation.cpp
  cpp/src/verdict.cpp
  cpp/src/batch.cpp
  cpp/src/lanes_avx2.cpp
  cpp/src/lanes_portable.cpp
)
target_include_directories(qcar_plant PUBLIC cpp/include)
target_link_libraries(qcar_plant PUBLIC Eigen3::Eigen SUNDIALS::cvode_shared SUNDIALS::nvecserial_shared
  SUNDIALS::sunlinsoldense_shared SUNDIALS::sunmatrixdense_shared Threads::Threads)

# The mu engine: the D-G upper bound's optimisers (Eigen only; knows nothing of the plant).
add_library(qcar_mu STATIC
  cpp/src/mu_upper.cpp
  cpp/src/mu_lmi.cpp
)
target_include_directories(qcar_mu PUBLIC cpp/include)
target_link_libraries(qcar_mu PUBLIC Eigen3::Eigen)

# errno is never read: lets the compiler inline sqrt (8 % fewer instructions per step, callgrind).
# No contraction to fused multiply-adds: the batch's SIMD lanes must round as the scalar stepper
# does, on every CPU (no -march either: lanes_avx2.cpp asks for AVX2 itself, used where present).
target_compile_options(qcar_plant PRIVATE -Wall -Wextra -fno-math-errno -ffp-contract=off)
target_compile_options(qcar_mu PRIVATE -Wall -Wextra -fno-math-errno)
# complex products and quotients without C99 Annex G's NaN + jNaN recovery (the mu code checks
# finiteness itself; finite products are unchanged, quotients may differ in the last bit, and the
# bound is numpy's lambda_max anyway): the D-G LMI's Newton step 13 % faster
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-fcx-fortran-rules QCAR_HAVE_CX_FORTRAN_RULES)  # (GCC's; other compilers: without)
if(QCAR_HAVE_CX_FORTRAN_RULES)
  target_compile_options(qcar_mu PRIVATE -fcx-fortran-rules)
endif()

if(QCAR_BUILD_PYTHON)
  find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_plant cpp/bindings/plant.cpp cpp/bindings/lockstep.cpp)
  target_link_libraries(_plant PRIVATE qcar_plant)
  pybind11_add_module(_mu cpp/bindings/mu.cpp)
  target_link_libraries(_mu PRIVATE qcar_mu)
  if(SKBUILD)
    install(TARGETS _plant DESTINATION qcar)
    install(TARGETS _mu DESTINATION qcar/robust)
    # The rig as data (qcar.dbc for qcar hil, testrig.toml, examples) inside the wheel: a user
    # installs the wheel, not the checkout (qcar.rigdata finds either).
    install(DIRECTORY rig/ DESTINATION qcar/rig)
  endif()
endif()

option(QCAR_BUILD_FMU "Build the FMI co-simulation FMUs (the rig, the velocity law)" ON)
if(QCAR_BUILD_FMU)
  add_subdirectory(cpp/fmu)
endif()

if(QCAR_BUILD_TESTS)
  enable_testing()
  # Each test links only the library it tests: test_mu_* the mu engine, the others the plant.
  file(GLOB _qcar_tests CONFIGURE_DEPENDS cpp/tests/test_*.cpp)
  foreach(_src ${_qcar_tests})
    get_filename_component(_name ${_src} NAME_WE)
    add_executable(${_name} ${_src})
    if(_name MATCHES "^test_mu_")
      target_link_libraries(${_name} PRIVATE qcar_mu)
    else()
      target_link_libraries(${_name} PRIVATE qcar_plant)
    endif()
    add_test(NAME ${_name} COMMAND ${_name})
  endforeach()
endif()
