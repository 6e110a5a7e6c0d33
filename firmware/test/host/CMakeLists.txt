# Host-side GoogleTest suite for the hardware-free firmware library bm_core.
#   cmake -S firmware/test/host -B build/firmware-host
#   cmake --build build/firmware-host -j2 && ctest --test-dir build/firmware-host
# Two executables run the same tests: a plain build and one with AddressSanitizer and
# UndefinedBehaviorSanitizer (BM_SANITIZERS=OFF skips the second).
cmake_minimum_required(VERSION 3.16)
project(bm_core_host_tests CXX)

set(CMAKE_CXX_STANDARD 11)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(BM_SANITIZERS "Also build and run the tests with -fsanitize=address,undefined" ON)

find_package(GTest REQUIRED)
find_package(Threads REQUIRED)

get_filename_component(BM_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/../../.." ABSOLUTE)
set(BM_CORE_DIR "${BM_ROOT}/firmware/lib/bm_core")
set(BM_VECTORS "${BM_ROOT}/tests/vectors/protocol.txt")

set(BM_CORE_SOURCES
  ${BM_CORE_DIR}/motor_record.cpp
  ${BM_CORE_DIR}/motor_tune.cpp
  ${BM_CORE_DIR}/protocol.cpp
  ${BM_CORE_DIR}/rig.cpp
  ${BM_CORE_DIR}/settings.cpp
  ${BM_CORE_DIR}/speed_controller.cpp
  ${BM_CORE_DIR}/stability_gate.cpp
  ${BM_CORE_DIR}/tachometer.cpp
  ${BM_CORE_DIR}/trigger.cpp
)
file(GLOB BM_TEST_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp")

function(bm_add_tests name)
  add_executable(${name} ${BM_TEST_SOURCES} ${BM_CORE_SOURCES})
  target_include_directories(${name} PRIVATE ${BM_CORE_DIR} ${BM_ROOT}/firmware/include
                             ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_options(${name} PRIVATE -Wall -Wextra -Werror ${ARGN})
  target_link_options(${name} PRIVATE ${ARGN})
  target_compile_definitions(${name} PRIVATE BM_VECTORS_FILE="${BM_VECTORS}")
  target_link_libraries(${name} PRIVATE GTest::gtest GTest::gtest_main Threads::Threads)
  add_test(NAME ${name} COMMAND ${name})
endfunction()

enable_testing()
bm_add_tests(bm_host_tests)
if(BM_SANITIZERS)
  bm_add_tests(bm_host_tests_asan -fsanitize=address,undefined -fno-sanitize-recover=all
               -fno-omit-frame-pointer -O1 -g)
  # GCC 12 reports a false maybe-uninitialized inside libstdc++'s <regex> under the sanitizers.
  target_compile_options(bm_host_tests_asan PRIVATE -Wno-maybe-uninitialized)
endif()
