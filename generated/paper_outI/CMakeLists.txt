# paper_outI: casroll's generated controller as a C library (no Python needed).
#
# Written by casroll 0.1.0 (casroll.codegen.standalone) beside the sources it builds;
# do not edit: regenerate with
#   python3 -m casroll.codegen --no-compile   (the default model)
#   casroll codegen --out DIR                 (a configured model)
# (manifest.json lists every file of this folder with its SHA-256).
#
# In your CMake project (no find_package needed):
#   add_subdirectory(path/to/paper_outI paper_outI)
#   target_link_libraries(your_target PRIVATE paper_outI)   # or casroll::paper_outI
#   #include "paper_outI_rt.h"      /* allocation-free calls, includes the rest */
#   #include "paper_outI_layout.h"  /* sizes and indices: no index literals */
# On its own:
#   cmake -S path/to/paper_outI -B build            (Release unless CMAKE_BUILD_TYPE is given)
#   cmake --build build
#   cmake --install build --prefix /opt/casroll
# An installed copy is then also found by find_package(paper_outI) (CMAKE_PREFIX_PATH).
#
# Options (-D<option>=ON/OFF):
#   PAPER_OUTI_SHARED  [OFF]  also build the shared library paper_outI_shared (libpaper_outI.so)
#   PAPER_OUTI_NATIVE  [OFF]  -march=native: this CPU's vector instructions (casroll's Python
#       build uses them: a law about 30 % faster); the library then needs a CPU like this
#   PAPER_OUTI_INSTALL [ON]   the install rules
# Always: C99, position-independent code, libm, and on GCC/Clang -ffp-contract=off (no
# FMA contraction: the same numbers as casroll's Python side, to round-off).

cmake_minimum_required(VERSION 3.15)
project(paper_outI LANGUAGES C)

include(GNUInstallDirs)

if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR AND NOT CMAKE_BUILD_TYPE
   AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(PAPER_OUTI_SHARED "Also build the shared library paper_outI_shared" OFF)
option(PAPER_OUTI_NATIVE "Compile paper_outI for this machine's CPU (-march=native)" OFF)
option(PAPER_OUTI_INSTALL "Generate the install rules of paper_outI" ON)

set(PAPER_OUTI_SOURCES
  ${CMAKE_CURRENT_LIST_DIR}/paper_outI_control.c
  ${CMAKE_CURRENT_LIST_DIR}/paper_outI_dynamics.c
  ${CMAKE_CURRENT_LIST_DIR}/paper_outI_forces.c
  ${CMAKE_CURRENT_LIST_DIR}/paper_outI_rt.c
)
set(PAPER_OUTI_HEADERS
  ${CMAKE_CURRENT_LIST_DIR}/paper_outI_control.h
  ${CMAKE_CURRENT_LIST_DIR}/paper_outI_dynamics.h
  ${CMAKE_CURRENT_LIST_DIR}/paper_outI_forces.h
  ${CMAKE_CURRENT_LIST_DIR}/paper_outI_layout.h
  ${CMAKE_CURRENT_LIST_DIR}/paper_outI_rt.h
)

# The sources are compiled once (position-independent), for both libraries.
add_library(paper_outI_objects OBJECT ${PAPER_OUTI_SOURCES})
set_target_properties(paper_outI_objects PROPERTIES
  C_STANDARD 99
  C_STANDARD_REQUIRED ON
  C_EXTENSIONS OFF
  POSITION_INDEPENDENT_CODE ON)
target_include_directories(paper_outI_objects PRIVATE ${CMAKE_CURRENT_LIST_DIR})
target_compile_options(paper_outI_objects PRIVATE
  $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-ffp-contract=off>
  $<$<C_COMPILER_ID:GNU>:-fno-semantic-interposition>)
if(PAPER_OUTI_NATIVE)
  target_compile_options(paper_outI_objects PRIVATE
    $<$<C_COMPILER_ID:GNU,Clang,AppleClang>:-march=native>)
endif()

function(paper_outI_interface target)
  target_include_directories(${target} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_LIST_DIR}>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/paper_outI>)
  if(NOT WIN32)
    target_link_libraries(${target} PUBLIC m)
  endif()
endfunction()

add_library(paper_outI STATIC $<TARGET_OBJECTS:paper_outI_objects>)
paper_outI_interface(paper_outI)
add_library(casroll::paper_outI ALIAS paper_outI)
set(PAPER_OUTI_TARGETS paper_outI)

if(PAPER_OUTI_SHARED)
  add_library(paper_outI_shared SHARED $<TARGET_OBJECTS:paper_outI_objects>)
  paper_outI_interface(paper_outI_shared)
  if(NOT WIN32)
    set_target_properties(paper_outI_shared PROPERTIES OUTPUT_NAME paper_outI)
  endif()
  add_library(casroll::paper_outI_shared ALIAS paper_outI_shared)
  list(APPEND PAPER_OUTI_TARGETS paper_outI_shared)
endif()

if(PAPER_OUTI_INSTALL)
  install(TARGETS ${PAPER_OUTI_TARGETS} EXPORT paper_outITargets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
    RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  install(FILES ${PAPER_OUTI_HEADERS} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/paper_outI)
  install(FILES ${CMAKE_CURRENT_LIST_DIR}/manifest.json
    DESTINATION ${CMAKE_INSTALL_DATADIR}/paper_outI)
  install(EXPORT paper_outITargets NAMESPACE casroll:: FILE paper_outIConfig.cmake
    DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/paper_outI)
endif()
