# libFuzzer targets, built with the rest of the x86-asan preset (DVR_BUILD_FUZZERS; clang only).
# scripts/test.sh runs each for a bounded time on a copy of its seed corpus (corpus/<target>);
# make_seeds.sh regenerates the seed corpus (dvr_fuzz_make_seeds and the golden scene's JSON).
function(dvr_add_fuzzer name)
  add_executable(${name} ${ARGN})
  dvr_project_target(${name})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endfunction()

dvr_add_fuzzer(fuzz_model_file fuzz_model_file.cpp)
target_link_libraries(fuzz_model_file PRIVATE dvr_weights)

dvr_add_fuzzer(fuzz_scene fuzz_scene.cpp)
target_link_libraries(fuzz_scene PRIVATE dvr_scene)

dvr_add_fuzzer(fuzz_cli fuzz_cli.cpp)
target_link_libraries(fuzz_cli PRIVATE dvr_cli_options)

# Writes the generated seeds (model files through ModelWriter, images through OpenCV).
if(DVR_WITH_OPENCV)
add_executable(dvr_fuzz_make_seeds make_seeds.cpp)
dvr_project_target(dvr_fuzz_make_seeds)
target_link_libraries(dvr_fuzz_make_seeds PRIVATE dvr_weights dvr_opencv)
endif()
