# The examples, built against an installed diffvla package:
#   cmake -S examples -B build-examples -DCMAKE_PREFIX_PATH=<prefix>
# plan_cycle_cpp links libdiffvla.so (diffvla::diffvla), plan_cycle_cpp_static libdiffvla.a
# (diffvla::diffvla_static) and plan_cycle_c the C example against libdiffvla.a. Inside the
# project's own build (DVR_BUILD_EXAMPLES) the same targets come from the build tree.
cmake_minimum_required(VERSION 3.22)
project(diffvla_examples LANGUAGES C CXX)

if(NOT TARGET diffvla::diffvla_static)
  find_package(diffvla 0.1 REQUIRED)
endif()

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Werror)
endif()

if(TARGET diffvla::diffvla)
  add_executable(plan_cycle_cpp plan_cycle.cpp)
  target_link_libraries(plan_cycle_cpp PRIVATE diffvla::diffvla)
endif()
add_executable(plan_cycle_cpp_static plan_cycle.cpp)
target_link_libraries(plan_cycle_cpp_static PRIVATE diffvla::diffvla_static)
add_executable(plan_cycle_c plan_cycle.c)
target_link_libraries(plan_cycle_c PRIVATE diffvla::diffvla_static)
