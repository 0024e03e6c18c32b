# C examples on casroll's generated controller (generated/paper_outI), without Python:
#
#   cmake -S examples/c -B build/c          # Release; the law built for this CPU
#   cmake --build build/c
#   build/c/controller_demo examples/c/centering.txt   # the law, a rollout, step by step
#   build/c/rt_loop examples/c/centering.txt           # the fixed-rate real-time loop
#   build/c/bench_law examples/c/centering.txt         # the law in a tight loop
#   ctest --test-dir build/c                           # the two programs, as checks
#
# The generated folder is used by add_subdirectory (its own CMakeLists.txt, the library
# target paper_outI); another folder of the same model: -DCASROLL_GENERATED=DIR. The
# Makefile beside this file builds the same programs with make alone.

cmake_minimum_required(VERSION 3.15)
project(casroll_c_examples LANGUAGES C)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CASROLL_GENERATED "${CMAKE_CURRENT_SOURCE_DIR}/../../generated/paper_outI"
    CACHE PATH "the folder of generated code (casroll codegen --out DIR)")
# The examples time the law: built for this CPU, as casroll's own build of it.
option(PAPER_OUTI_NATIVE "Compile paper_outI for this machine's CPU (-march=native)" ON)
option(PAPER_OUTI_INSTALL "Generate the install rules of paper_outI" OFF)
add_subdirectory(${CASROLL_GENERATED} paper_outI)

foreach(program controller_demo rt_loop bench_law)
  if(program STREQUAL "controller_demo")
    add_executable(${program} main.c)
  else()
    add_executable(${program} ${program}.c)
  endif()
  set_target_properties(${program} PROPERTIES
    C_STANDARD 99
    C_STANDARD_REQUIRED ON
    C_EXTENSIONS OFF)
  target_compile_options(${program} PRIVATE
    $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-Wall -Wextra -pedantic>)
  target_link_libraries(${program} PRIVATE paper_outI)
endforeach()

enable_testing()
add_test(NAME controller_demo
         COMMAND controller_demo ${CMAKE_CURRENT_SOURCE_DIR}/centering.txt)
add_test(NAME rt_loop COMMAND rt_loop ${CMAKE_CURRENT_SOURCE_DIR}/centering.txt --free-run)
