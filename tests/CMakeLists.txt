# Test executables. Under a cross build CMAKE_CROSSCOMPILING_EMULATOR (qemu-aarch64) runs them.
function(dvr_add_test name)
  add_executable(${name} ${ARGN})
  dvr_project_target(${name})
  target_link_libraries(${name} PRIVATE dvr_test_support GTest::gtest_main)
  add_test(NAME ${name} COMMAND ${name} --gtest_color=no)
endfunction()

add_library(dvr_test_support INTERFACE)
if(CMAKE_CROSSCOMPILING)
  # Under qemu the sweeps are cut down (emulation is ~55x slower); the shapes still cover every
  # tail and remainder case.
  target_compile_definitions(dvr_test_support INTERFACE DVR_TEST_EMULATED=1)
endif()
target_link_libraries(dvr_test_support INTERFACE dvr_kernels OpenMP::OpenMP_CXX Threads::Threads)

dvr_add_test(test_core kernels/test_core.cpp)
