# The latency-regression gate (tests/perf/README.md): count_stages counts the instructions of every
# stage under callgrind, perf_gate.py compares them with the baseline stored here. The counts
# depend on the compiler and its flags, so the gate runs in the GCC release build only (the
# x86-release preset); the other builds still build the driver.
add_executable(count_stages count_stages.cpp)
dvr_project_target(count_stages)
target_link_libraries(count_stages PRIVATE dvr_scene)

if(DVR_ARCH STREQUAL "x86_64" AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_BUILD_TYPE STREQUAL "Release"
   AND NOT DVR_BUILD_FUZZERS)
  set(_dvr_perf_scene ${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny/scene)
  foreach(_case vla_tiny vla_tiny_q8_vision)
    add_test(NAME perf_gate_${_case}
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/perf_gate.py
                     --driver $<TARGET_FILE:count_stages>
                     --model ${CMAKE_CURRENT_BINARY_DIR}/../${_case}_seed1.dvr --scene ${_dvr_perf_scene}
                     --baseline ${CMAKE_CURRENT_SOURCE_DIR}/instructions_${_case}.json
                     --work ${CMAKE_CURRENT_BINARY_DIR}/${_case})
  endforeach()
  set_tests_properties(perf_gate_vla_tiny PROPERTIES FIXTURES_REQUIRED vla_tiny_model LABELS perf)
  set_tests_properties(perf_gate_vla_tiny_q8_vision PROPERTIES FIXTURES_REQUIRED vla_tiny_q8_vision
                       LABELS perf)
endif()

# The wall-time A/B script (scripts/ab_latency.py), one binary against itself in a few seconds.
add_test(NAME test_ab_latency
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_ab_latency.py $<TARGET_FILE:diffvla>
                 ${CMAKE_CURRENT_BINARY_DIR}/../vla_tiny_seed1.dvr ${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny/scene
                 ${CMAKE_CURRENT_BINARY_DIR}/ab)
set_tests_properties(test_ab_latency PROPERTIES FIXTURES_REQUIRED vla_tiny_model)
