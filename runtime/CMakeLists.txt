# The session (no OpenCV: what an ECU links) ...
add_library(dvr_runtime STATIC session.cpp model_gen.cpp planning_result.cpp json_value.cpp
  planner.cpp vla_outcome.cpp latency.cpp build_info.cpp worker_pool.cpp c_api.cpp)
dvr_project_target(dvr_runtime)
# The public headers (include/diffvla): the C API and its C++ wrapper.
target_include_directories(dvr_runtime PUBLIC ${PROJECT_SOURCE_DIR}/include)
target_link_libraries(dvr_runtime PUBLIC dvr_graph OpenMP::OpenMP_CXX Threads::Threads)

# The build's provenance (version, git revision, compiler, flags), regenerated at every build and
# rewritten only when it changes: runtime/build_info.h reads it.
string(TOUPPER "${CMAKE_BUILD_TYPE}" _dvr_build_type)
set(_dvr_flags "${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${_dvr_build_type}} ${DVR_COMMON_OPTIONS} ${DVR_BASELINE_FLAGS}")
string(REPLACE ";" " " _dvr_flags "${_dvr_flags}")
string(STRIP "${_dvr_flags}" _dvr_flags)
set(DVR_BUILD_INFO_HEADER ${CMAKE_CURRENT_BINARY_DIR}/generated/dvr_build_info.h)
add_custom_target(dvr_build_info
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DOUT=${DVR_BUILD_INFO_HEADER}
          -DVERSION=${PROJECT_VERSION}
          "-DCOMPILER=${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}"
          "-DFLAGS=${_dvr_flags}" -P ${PROJECT_SOURCE_DIR}/cmake/build_info.cmake
  BYPRODUCTS ${DVR_BUILD_INFO_HEADER}
  COMMENT "Build provenance"
  VERBATIM)
add_dependencies(dvr_runtime dvr_build_info)
set_source_files_properties(build_info.cpp PROPERTIES OBJECT_DEPENDS ${DVR_BUILD_INFO_HEADER})
target_include_directories(dvr_runtime PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)

# ... scene folders (image decoding with libpng and libjpeg) ...
add_library(dvr_scene STATIC scene.cpp)
dvr_project_target(dvr_scene)
target_link_libraries(dvr_scene PUBLIC dvr_runtime PRIVATE PNG::PNG JPEG::JPEG)

# ... and pictures (drawn with OpenCV core/imgproc, written with libpng / libjpeg; without OpenCV
# write_visualization refuses).
add_library(dvr_viz STATIC viz.cpp)
dvr_project_target(dvr_viz)
target_link_libraries(dvr_viz PUBLIC dvr_scene)
if(DVR_WITH_OPENCV)
  target_link_libraries(dvr_viz PRIVATE dvr_opencv_draw PNG::PNG JPEG::JPEG)
endif()

add_library(dvr_cli_options STATIC cli/args.cpp cli/options.cpp)
dvr_project_target(dvr_cli_options)
target_link_libraries(dvr_cli_options PUBLIC dvr_runtime)

add_executable(diffvla cli/diffvla.cpp)
dvr_project_target(diffvla)
target_link_libraries(diffvla PRIVATE dvr_scene dvr_viz dvr_cli_options)
