# Test executables. Under a cross build CMAKE_CROSSCOMPILING_EMULATOR (qemu-aarch64) runs them.
function(dvr_add_test name)
  add_executable(${name} ${ARGN})
  dvr_project_target(${name})
  target_link_libraries(${name} PRIVATE dvr_test_support GTest::gtest_main)
  add_test(NAME ${name} COMMAND ${name} --gtest_color=no)
endfunction()

add_library(dvr_test_support INTERFACE)
if(CMAKE_CROSSCOMPILING_EMULATOR)
  # Under qemu the sweeps are cut down (emulation is ~55x slower); the shapes still cover every
  # tail and remainder case.
  target_compile_definitions(dvr_test_support INTERFACE DVR_TEST_EMULATED=1)
endif()
target_link_libraries(dvr_test_support INTERFACE dvr_kernels OpenMP::OpenMP_CXX Threads::Threads)

dvr_add_test(test_core kernels/test_core.cpp)
dvr_add_test(test_msda kernels/test_msda.cpp)
dvr_add_test(test_bev_sample kernels/test_bev_sample.cpp)
dvr_add_test(test_gemm_f32 kernels/test_gemm_f32.cpp)
dvr_add_test(test_conv2d_f32 kernels/test_conv2d_f32.cpp)
dvr_add_test(test_patch_embed_f32 kernels/test_patch_embed_f32.cpp)
dvr_add_test(test_qgemm kernels/test_qgemm.cpp)
if(DVR_ARCH STREQUAL "x86_64")
  dvr_add_test(test_math kernels/test_math.cpp kernels/math_probe_avx2.cpp kernels/math_probe_avx512.cpp)
  dvr_isa_sources(avx2 kernels/math_probe_avx2.cpp)
  dvr_isa_sources(avx512 kernels/math_probe_avx512.cpp)
else()
  dvr_add_test(test_math kernels/test_math.cpp kernels/math_probe_neon.cpp)
endif()
dvr_add_test(test_norm kernels/test_norm.cpp)
dvr_add_test(test_elementwise kernels/test_elementwise.cpp)
dvr_add_test(test_attention kernels/test_attention.cpp)
dvr_add_test(test_resize_normalize kernels/test_resize_normalize.cpp)
dvr_add_test(test_pixel_format kernels/test_pixel_format.cpp)
dvr_add_test(test_pool kernels/test_pool.cpp)
dvr_add_test(test_broadcast kernels/test_broadcast.cpp)
dvr_add_test(test_layout kernels/test_layout.cpp)
dvr_add_test(test_planning kernels/test_planning.cpp)
dvr_add_test(test_arbiter kernels/test_arbiter.cpp)

if(NOT DVR_KERNELS_ONLY)
  dvr_add_test(test_memory_plan graph/test_memory_plan.cpp)
  target_link_libraries(test_memory_plan PRIVATE dvr_graph)
  dvr_add_test(test_ops graph/test_ops.cpp)
  target_link_libraries(test_ops PRIVATE dvr_graph)
  dvr_add_test(test_session runtime/test_session.cpp support/alloc_counter.cpp)
  target_link_libraries(test_session PRIVATE dvr_runtime)
  dvr_add_test(test_latency runtime/test_latency.cpp)
  target_link_libraries(test_latency PRIVATE dvr_runtime)
  dvr_add_test(test_worker_pool runtime/test_worker_pool.cpp)
  target_link_libraries(test_worker_pool PRIVATE dvr_runtime)
  dvr_add_test(test_e2e runtime/test_e2e.cpp support/alloc_counter.cpp)
  target_link_libraries(test_e2e PRIVATE dvr_runtime)
  # Agreement with the PyTorch reference: the fixture exports the tiny model with the Python tools
  # (run on the build host, also in a cross build), the test runs it on the golden scene.
  # The stored goldens were made with the real vocabulary (../shared/data/vocab). Where that folder
  # is absent the exporter falls back to its generated vocabulary, so the reference is run again
  # (a fixture) and the runtime is compared with those fresh outputs instead.
  set(DVR_VOCAB_DIR "${PROJECT_SOURCE_DIR}/../shared/data/vocab" CACHE PATH "trajectory vocabularies")
  set(_dvr_py_env "PYTHONPATH=${PROJECT_SOURCE_DIR}/weights/python;DVR_VOCAB_DIR=${DVR_VOCAB_DIR}")
  # The golden comparisons and test_scene make and read images with OpenCV: without it
  # (DVR_WITH_OPENCV=OFF) they are not built.
  if(NOT DVR_WITH_OPENCV)
    message(STATUS "No OpenCV: test_e2e_golden, test_vla_golden, test_scene and the fuzz seed "
                   "maker are not built")
  endif()
  if(DVR_WITH_OPENCV)
  dvr_add_test(test_e2e_golden runtime/test_e2e_golden.cpp support/golden_compare.cpp)
  target_link_libraries(test_e2e_golden PRIVATE dvr_runtime dvr_opencv)
  endif()
  add_test(NAME e2e_tiny_export
           COMMAND /usr/bin/python3 -m dvr_model export-e2e --config tiny --seed 1
                   --out ${CMAKE_CURRENT_BINARY_DIR}/e2e_tiny_seed1.dvr)
  set(_dvr_golden_tiny ${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny)
  set(_dvr_golden_medium ${PROJECT_SOURCE_DIR}/tests/golden/e2e_medium)
  set(_dvr_tiny_fixtures e2e_tiny_export)
  if(NOT EXISTS "${DVR_VOCAB_DIR}/trajectory_anchors_32.npy")
    message(STATUS "No trajectory vocabulary in ${DVR_VOCAB_DIR}: the E2E golden tests regenerate "
                   "the reference outputs with the generated vocabulary")
    set(_dvr_golden_tiny ${CMAKE_CURRENT_BINARY_DIR}/golden_regenerated/e2e_tiny)
    add_test(NAME e2e_tiny_golden_regenerate
             COMMAND /usr/bin/python3 -m dvr_model golden --config tiny --seed 1 --out ${_dvr_golden_tiny})
    set_tests_properties(e2e_tiny_golden_regenerate PROPERTIES ENVIRONMENT "${_dvr_py_env}")
    list(APPEND _dvr_tiny_fixtures e2e_tiny_golden_regenerate)
  endif()
  set_tests_properties(${_dvr_tiny_fixtures} PROPERTIES FIXTURES_SETUP e2e_tiny_model
                       ENVIRONMENT "${_dvr_py_env}")
  if(DVR_WITH_OPENCV)
  set_tests_properties(test_e2e_golden PROPERTIES FIXTURES_REQUIRED e2e_tiny_model
                       ENVIRONMENT "DVR_E2E_MODEL=${CMAKE_CURRENT_BINARY_DIR}/e2e_tiny_seed1.dvr;DVR_E2E_GOLDEN_DIR=${_dvr_golden_tiny}")
  endif()
  # Stored output hashes of the tiny model on the golden scene, checked on both architectures.
  # Scene folders: validation of every file a scene brings in (docs/SCENE_FORMAT.md).
  if(DVR_WITH_OPENCV)
  dvr_add_test(test_scene runtime/test_scene.cpp)
  target_link_libraries(test_scene PRIVATE dvr_scene dvr_opencv)
  target_compile_definitions(test_scene PRIVATE DVR_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  endif()
  # Decoding against images with known pixels, written without any image library.
  dvr_add_test(test_scene_decode runtime/test_scene_decode.cpp)
  target_link_libraries(test_scene_decode PRIVATE dvr_scene JPEG::JPEG)
  dvr_add_test(test_e2e_hashes runtime/test_e2e_hashes.cpp)
  target_link_libraries(test_e2e_hashes PRIVATE dvr_scene)
  set_tests_properties(test_e2e_hashes PROPERTIES FIXTURES_REQUIRED e2e_tiny_model
                       ENVIRONMENT "DVR_E2E_MODEL=${CMAKE_CURRENT_BINARY_DIR}/e2e_tiny_seed1.dvr;DVR_E2E_SCENE_DIR=${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny/scene;DVR_E2E_HASHES=${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny/runtime_hashes.txt")
  # The medium golden (full widths, V = 8192; ~90 GFLOP per cycle): natively only, its scene
  # rendered by the Python tools.
  if(NOT CMAKE_CROSSCOMPILING_EMULATOR AND DVR_WITH_OPENCV)
    add_test(NAME e2e_medium_export
             COMMAND /usr/bin/python3 -m dvr_model export-e2e --config medium --seed 1
                     --out ${CMAKE_CURRENT_BINARY_DIR}/e2e_medium_seed1.dvr)
    add_test(NAME e2e_medium_scene
             COMMAND /usr/bin/python3 -m dvr_model scene --config medium
                     --out ${CMAKE_CURRENT_BINARY_DIR}/e2e_medium_scene)
    set(_dvr_medium_fixtures e2e_medium_export e2e_medium_scene)
    if(NOT EXISTS "${DVR_VOCAB_DIR}/trajectory_anchors_8192.npy")
      set(_dvr_golden_medium ${CMAKE_CURRENT_BINARY_DIR}/golden_regenerated/e2e_medium)
      add_test(NAME e2e_medium_golden_regenerate
               COMMAND /usr/bin/python3 -m dvr_model golden --config medium --seed 1
                       --out ${_dvr_golden_medium} --scene ${CMAKE_CURRENT_BINARY_DIR}/e2e_medium_scene_ref)
      list(APPEND _dvr_medium_fixtures e2e_medium_golden_regenerate)
    endif()
    set_tests_properties(${_dvr_medium_fixtures} PROPERTIES FIXTURES_SETUP e2e_medium
                         ENVIRONMENT "${_dvr_py_env}")
    add_test(NAME test_e2e_golden_medium COMMAND test_e2e_golden --gtest_color=no)
    set_tests_properties(test_e2e_golden_medium PROPERTIES FIXTURES_REQUIRED e2e_medium
                         ENVIRONMENT "DVR_E2E_MODEL=${CMAKE_CURRENT_BINARY_DIR}/e2e_medium_seed1.dvr;DVR_E2E_GOLDEN_DIR=${_dvr_golden_medium};DVR_E2E_SCENE_DIR=${CMAKE_CURRENT_BINARY_DIR}/e2e_medium_scene")
  endif()
  # The VLA branch (weights/VLA.md) on the tiny combined model (both branches) the fixture exports
  # on the build host: its stored output hashes on both architectures; natively, the exactness,
  # allocation and two-rate tests and `diffvla run`; with the real vocabulary (the goldens' E2E
  # score, which the arbiter compares with, depends on it), the agreement with the reference
  # (tests/golden/vla_tiny, vla_medium).
  add_test(NAME vla_tiny_export
           COMMAND /usr/bin/python3 -m dvr_model export --config tiny --branches e2e,vla --seed 1
                   --llm-weights q4_0 --quiet --out ${CMAKE_CURRENT_BINARY_DIR}/vla_tiny_seed1.dvr)
  set_tests_properties(vla_tiny_export PROPERTIES FIXTURES_SETUP vla_tiny_model
                       ENVIRONMENT "${_dvr_py_env}")
  add_test(NAME test_vla_hashes COMMAND test_e2e_hashes --gtest_color=no)
  set_tests_properties(test_vla_hashes PROPERTIES FIXTURES_REQUIRED vla_tiny_model
                       ENVIRONMENT "DVR_E2E_MODEL=${CMAKE_CURRENT_BINARY_DIR}/vla_tiny_seed1.dvr;DVR_E2E_SCENE_DIR=${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny/scene;DVR_E2E_HASHES=${PROJECT_SOURCE_DIR}/tests/golden/vla_tiny/runtime_hashes.txt")
  if(NOT CMAKE_CROSSCOMPILING_EMULATOR)
    set(_dvr_vla_tiny_env "DVR_VLA_MODEL=${CMAKE_CURRENT_BINARY_DIR}/vla_tiny_seed1.dvr;DVR_VLA_GOLDEN_DIR=${PROJECT_SOURCE_DIR}/tests/golden/vla_tiny;DVR_VLA_SCENE_DIR=${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny/scene")
    dvr_add_test(test_vla runtime/test_vla.cpp support/alloc_counter.cpp)
    target_link_libraries(test_vla PRIVATE dvr_runtime)
    set_tests_properties(test_vla PROPERTIES FIXTURES_REQUIRED vla_tiny_model
                         ENVIRONMENT "${_dvr_vla_tiny_env}")
    dvr_add_test(test_c_api runtime/test_c_api.cpp runtime/c_api_no_exceptions.cpp
                 support/alloc_counter.cpp)
    set_source_files_properties(runtime/c_api_no_exceptions.cpp PROPERTIES COMPILE_OPTIONS -fno-exceptions)
    target_link_libraries(test_c_api PRIVATE dvr_runtime)
    set_tests_properties(test_c_api PROPERTIES FIXTURES_REQUIRED vla_tiny_model
                         ENVIRONMENT "${_dvr_vla_tiny_env}")
    add_test(NAME test_cli_run
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_cli_run.py
                     $<TARGET_FILE:diffvla> ${CMAKE_CURRENT_BINARY_DIR}/vla_tiny_seed1.dvr
                     ${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny/scene
                     ${CMAKE_CURRENT_BINARY_DIR}/cli_run)
    set_tests_properties(test_cli_run PROPERTIES FIXTURES_REQUIRED vla_tiny_model)
    add_test(NAME test_cli_fail_closed
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_cli_fail_closed.py
                     $<TARGET_FILE:diffvla> ${CMAKE_CURRENT_BINARY_DIR}/vla_tiny_seed1.dvr
                     ${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny/scene
                     ${CMAKE_CURRENT_BINARY_DIR}/cli_fail_closed)
    set_tests_properties(test_cli_fail_closed PROPERTIES FIXTURES_REQUIRED vla_tiny_model
                         ENVIRONMENT "${_dvr_py_env}")
    add_test(NAME test_cli_usage
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/test_cli_usage.py
                     $<TARGET_FILE:diffvla> ${PROJECT_SOURCE_DIR})
  endif()
  if(NOT CMAKE_CROSSCOMPILING_EMULATOR AND DVR_WITH_OPENCV AND EXISTS "${DVR_VOCAB_DIR}/trajectory_anchors_32.npy")
    dvr_add_test(test_vla_golden runtime/test_vla_golden.cpp support/golden_compare.cpp)
    target_link_libraries(test_vla_golden PRIVATE dvr_runtime dvr_opencv)
    set_tests_properties(test_vla_golden PROPERTIES FIXTURES_REQUIRED vla_tiny_model
                         ENVIRONMENT "${_dvr_vla_tiny_env}")
    # The CLIP encoder linears in 8-bit blocks (export --vision-weights q8_0): the agreement
    # with tests/golden/vla_tiny_q8_vision and, on that model, the exactness tests.
    add_test(NAME vla_tiny_q8_vision_export
             COMMAND /usr/bin/python3 -m dvr_model export --config tiny --branches e2e,vla
                     --seed 1 --llm-weights q4_0 --vision-weights q8_0 --quiet
                     --out ${CMAKE_CURRENT_BINARY_DIR}/vla_tiny_q8_vision_seed1.dvr)
    set_tests_properties(vla_tiny_q8_vision_export PROPERTIES FIXTURES_SETUP vla_tiny_q8_vision
                         ENVIRONMENT "${_dvr_py_env}")
    set(_dvr_vla_q8v_env "DVR_VLA_MODEL=${CMAKE_CURRENT_BINARY_DIR}/vla_tiny_q8_vision_seed1.dvr;DVR_VLA_GOLDEN_DIR=${PROJECT_SOURCE_DIR}/tests/golden/vla_tiny_q8_vision;DVR_VLA_SCENE_DIR=${PROJECT_SOURCE_DIR}/tests/golden/e2e_tiny/scene")
    add_test(NAME test_vla_golden_q8_vision COMMAND test_vla_golden --gtest_color=no)
    add_test(NAME test_vla_q8_vision
             COMMAND test_vla --gtest_color=no --gtest_filter=VlaExactness.*:VlaSession.*)
    set_tests_properties(test_vla_golden_q8_vision test_vla_q8_vision PROPERTIES
                         FIXTURES_REQUIRED vla_tiny_q8_vision ENVIRONMENT "${_dvr_vla_q8v_env}")
    # Instruction counts per stage against a stored baseline, and the wall-time A/B script
    # (tests/perf/README.md).
    add_subdirectory(perf)
    # Medium: full widths, 2 views, 2 LLM layers over 301 tokens (a 1.0 GB file, ~1 min).
    if(EXISTS "${DVR_VOCAB_DIR}/trajectory_anchors_8192.npy")
      add_test(NAME vla_medium_export
               COMMAND /usr/bin/python3 -m dvr_model export --config medium --branches e2e,vla
                       --seed 1 --llm-weights q4_0 --quiet
                       --out ${CMAKE_CURRENT_BINARY_DIR}/vla_medium_seed1.dvr)
      add_test(NAME vla_medium_scene
               COMMAND /usr/bin/python3 -m dvr_model scene --config medium
                       --out ${CMAKE_CURRENT_BINARY_DIR}/vla_medium_scene)
      set_tests_properties(vla_medium_export vla_medium_scene PROPERTIES FIXTURES_SETUP vla_medium
                           ENVIRONMENT "${_dvr_py_env}")
      add_test(NAME test_vla_golden_medium COMMAND test_vla_golden --gtest_color=no)
      set_tests_properties(test_vla_golden_medium PROPERTIES FIXTURES_REQUIRED vla_medium
                           ENVIRONMENT "DVR_VLA_MODEL=${CMAKE_CURRENT_BINARY_DIR}/vla_medium_seed1.dvr;DVR_VLA_GOLDEN_DIR=${PROJECT_SOURCE_DIR}/tests/golden/vla_medium;DVR_VLA_SCENE_DIR=${CMAKE_CURRENT_BINARY_DIR}/vla_medium_scene")
    endif()
  endif()
  dvr_add_test(test_model_file weights/test_model_file.cpp)
  target_link_libraries(test_model_file PRIVATE dvr_weights)
  dvr_add_test(test_layouts_python weights/test_layouts_python.cpp)
  target_link_libraries(test_layouts_python PRIVATE dvr_weights)
  dvr_add_test(test_vla_layouts_python weights/test_vla_layouts_python.cpp)
  target_link_libraries(test_vla_layouts_python PRIVATE dvr_weights)
  # The x86 toolchain file sets CMAKE_SYSTEM_NAME, which marks even the native build as cross
  # compiling; an emulator is what says the binaries cannot run here directly.
  if(NOT CMAKE_CROSSCOMPILING_EMULATOR)
    add_test(NAME test_model_file_python
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/weights/test_dvr_model.py)
    add_test(NAME test_model_file_cross
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/weights/model_file_cross.py
                     $<TARGET_FILE:test_model_file>)
    add_test(NAME test_e2e_reference_python
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/weights/test_e2e_reference.py)
    add_test(NAME test_layouts_cross
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/weights/layouts_cross.py
                     $<TARGET_FILE:test_layouts_python>)
    # The model files through a GGUF reader written from the specification alone.
    add_test(NAME test_gguf_interop_python
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/weights/test_gguf_interop.py)
    set_tests_properties(test_model_file_python test_model_file_cross test_e2e_reference_python
                         test_layouts_cross test_gguf_interop_python PROPERTIES
                         ENVIRONMENT PYTHONPATH=${PROJECT_SOURCE_DIR}/weights/python)
    add_test(NAME test_vla_layouts_cross
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/weights/vla_layouts_cross.py
                     $<TARGET_FILE:test_vla_layouts_python>)
    add_test(NAME test_vla_reference_python
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/weights/test_vla_reference.py)
    # Hugging Face layouts through convert-hf; the converted files are planned with diffvla.
    add_test(NAME test_convert_hf_python
             COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/weights/test_convert_hf.py
                     $<TARGET_FILE:diffvla>)
    set_tests_properties(test_vla_layouts_cross test_vla_reference_python test_convert_hf_python
                         PROPERTIES ENVIRONMENT PYTHONPATH=${PROJECT_SOURCE_DIR}/weights/python)
  endif()
endif()

# libFuzzer targets (DVR_BUILD_FUZZERS, the x86-asan preset); scripts/test.sh runs them.
if(DVR_BUILD_FUZZERS AND NOT DVR_KERNELS_ONLY)
  add_subdirectory(fuzz)
endif()
