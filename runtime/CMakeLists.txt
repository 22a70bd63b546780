# The session (no OpenCV: what an ECU links) ...
add_library(dvr_runtime STATIC session.cpp model_gen.cpp planning_result.cpp json_value.cpp
  planner.cpp vla_outcome.cpp)
dvr_project_target(dvr_runtime)
target_link_libraries(dvr_runtime PUBLIC dvr_graph OpenMP::OpenMP_CXX Threads::Threads)

# ... and scene folders and pictures (image decoding and drawing with OpenCV).
add_library(dvr_scene STATIC scene.cpp viz.cpp)
dvr_project_target(dvr_scene)
target_link_libraries(dvr_scene PUBLIC dvr_runtime dvr_opencv)

add_library(dvr_cli_options STATIC cli/args.cpp cli/options.cpp)
dvr_project_target(dvr_cli_options)
target_link_libraries(dvr_cli_options PUBLIC dvr_runtime)

add_executable(diffvla cli/diffvla.cpp)
dvr_project_target(diffvla)
target_link_libraries(diffvla PRIVATE dvr_scene dvr_cli_options)
target_compile_definitions(diffvla PRIVATE DVR_VERSION="${PROJECT_VERSION}")
