# The model file format (FORMAT.md): reader, writer and CRC-32. The Python writer and reader the
# exporters use live in python/dvr_model.
set(DVR_WEIGHTS_SOURCES model_file.cpp model_writer.cpp crc32.cpp)
# Hardware CRC-32 paths, compiled with the instructions they use and chosen at run time.
if(DVR_ARCH STREQUAL "x86_64")
  list(APPEND DVR_WEIGHTS_SOURCES crc32_x86_pclmul.cpp)
  set_source_files_properties(crc32_x86_pclmul.cpp PROPERTIES COMPILE_OPTIONS "-mpclmul;-msse4.1")
else()
  list(APPEND DVR_WEIGHTS_SOURCES crc32_arm.cpp)
  set_source_files_properties(crc32_arm.cpp PROPERTIES COMPILE_OPTIONS "-march=armv8-a+crc")
endif()
add_library(dvr_weights STATIC ${DVR_WEIGHTS_SOURCES})
dvr_project_target(dvr_weights)
target_link_libraries(dvr_weights PUBLIC OpenMP::OpenMP_CXX)
