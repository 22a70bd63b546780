# The installable package: libdiffvla.a and libdiffvla.so (the C API), the public headers, the CMake
# package (diffvla::diffvla, diffvla::diffvla_static) and the pkg-config file diffvla.pc.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# The C API's version, read from its header: the shared library's SONAME is libdiffvla.so.<major>.
file(STRINGS ${PROJECT_SOURCE_DIR}/include/diffvla/diffvla.h _dvr_api_lines
     REGEX "^#define DVR_API_VERSION_(MAJOR|MINOR) [0-9]+$")
foreach(_l IN LISTS _dvr_api_lines)
  if(_l MATCHES "^#define DVR_API_VERSION_(MAJOR|MINOR) ([0-9]+)$")
    set(DVR_API_VERSION_${CMAKE_MATCH_1} ${CMAKE_MATCH_2})
  endif()
endforeach()
if(NOT DEFINED DVR_API_VERSION_MAJOR OR NOT DEFINED DVR_API_VERSION_MINOR)
  message(FATAL_ERROR "include/diffvla/diffvla.h defines no DVR_API_VERSION_MAJOR / _MINOR")
endif()

# Every object of the libraries an ECU links (no scene reader, no CLI, no OpenCV).
set(_dvr_package_parts dvr_kernels dvr_weights dvr_graph dvr_runtime)
set(_dvr_package_objects "")
foreach(_t IN LISTS _dvr_package_parts)
  list(APPEND _dvr_package_objects $<TARGET_OBJECTS:${_t}>)
endforeach()

# What a consumer of the static library links besides it: the OpenMP runtime and threads by name
# (libgomp and libpthread for g++), and libm.
set(DVR_PACKAGE_PRIVATE_LIBS ${OpenMP_CXX_LIB_NAMES} m)
list(REMOVE_DUPLICATES DVR_PACKAGE_PRIVATE_LIBS)

add_library(diffvla_static STATIC ${_dvr_package_objects})
set_target_properties(diffvla_static PROPERTIES OUTPUT_NAME diffvla EXPORT_NAME diffvla_static
                                                LINKER_LANGUAGE CXX)
target_include_directories(diffvla_static INTERFACE
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(diffvla_static INTERFACE
  $<BUILD_INTERFACE:OpenMP::OpenMP_CXX> $<BUILD_INTERFACE:Threads::Threads>
  $<INSTALL_INTERFACE:${DVR_PACKAGE_PRIVATE_LIBS}>)
add_library(diffvla::diffvla_static ALIAS diffvla_static)
set(_dvr_package_targets diffvla_static)

# The shared library exports the C API alone (cmake/package/diffvla.map) and links libgomp and
# libstdc++ dynamically. A fully static build (DVR_STATIC_EXECUTABLES) has no shared library.
if(NOT DVR_STATIC_EXECUTABLES)
  set(_dvr_map ${PROJECT_SOURCE_DIR}/cmake/package/diffvla.map)
  add_library(diffvla_shared SHARED ${_dvr_package_objects})
  set_target_properties(diffvla_shared PROPERTIES
    OUTPUT_NAME diffvla EXPORT_NAME diffvla LINKER_LANGUAGE CXX
    VERSION ${DVR_API_VERSION_MAJOR}.${DVR_API_VERSION_MINOR}.0 SOVERSION ${DVR_API_VERSION_MAJOR}
    LINK_DEPENDS ${_dvr_map})
  target_link_options(diffvla_shared PRIVATE "LINKER:--version-script=${_dvr_map}")
  # Every symbol resolved at link time, except under the sanitizers, whose runtimes are linked
  # into the executable only.
  if(NOT DVR_BUILD_FUZZERS AND NOT CMAKE_CXX_FLAGS MATCHES "-fsanitize")
    target_link_options(diffvla_shared PRIVATE "LINKER:--no-undefined")
  endif()
  target_link_libraries(diffvla_shared PRIVATE OpenMP::OpenMP_CXX Threads::Threads)
  target_include_directories(diffvla_shared INTERFACE
    $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  add_library(diffvla::diffvla ALIAS diffvla_shared)
  list(APPEND _dvr_package_targets diffvla_shared)
endif()

install(TARGETS ${_dvr_package_targets} EXPORT diffvlaTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/include/diffvla DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
        FILES_MATCHING PATTERN "*.h" PATTERN "*.hpp")
install(EXPORT diffvlaTargets NAMESPACE diffvla:: FILE diffvlaTargets.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/diffvla)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/package/diffvlaConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/package/diffvlaConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/diffvla)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/package/diffvlaConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/package/diffvlaConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/package/diffvlaConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/diffvla)

# diffvla.pc finds its prefix from its own place (${pcfiledir}), so an installed tree may be moved.
set(DVR_PC_LIBS_PRIVATE "")
foreach(_l IN LISTS DVR_PACKAGE_PRIVATE_LIBS ITEMS stdc++)
  string(APPEND DVR_PC_LIBS_PRIVATE " -l${_l}")
endforeach()
file(RELATIVE_PATH DVR_PC_PREFIX_FROM_PCDIR /${CMAKE_INSTALL_LIBDIR}/pkgconfig /)
string(REGEX REPLACE "/$" "" DVR_PC_PREFIX_FROM_PCDIR "${DVR_PC_PREFIX_FROM_PCDIR}")
configure_file(${PROJECT_SOURCE_DIR}/cmake/package/diffvla.pc.in
               ${CMAKE_CURRENT_BINARY_DIR}/package/diffvla.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/package/diffvla.pc
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

# The runner. Fully static, it links every library as an archive: libpng, libjpeg and zlib for the
# scene reader, but not OpenCV, whose archives need libraries the arm64 sysroot has no archives of
# (a static build of the runner takes DVR_WITH_OPENCV=OFF: no pictures).
set(DVR_PACKAGE_RUNNER ON)
if(DVR_STATIC_EXECUTABLES AND DVR_WITH_OPENCV)
  set(DVR_PACKAGE_RUNNER OFF)
  set_target_properties(diffvla PROPERTIES EXCLUDE_FROM_ALL ON)
  message(WARNING "DVR_STATIC_EXECUTABLES with DVR_WITH_OPENCV: the diffvla runner is not built "
                  "(OpenCV does not link statically); configure with -DDVR_WITH_OPENCV=OFF")
endif()
if(DVR_PACKAGE_RUNNER)
  install(TARGETS diffvla RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()

# The deployable artefact (DVR_STATIC_EXECUTABLES): its binaries, one path a line, in
# <build>/deploy_binaries.txt, which scripts/test_install.sh checks and runs.
function(dvr_write_deploy_list)
  set(_content "")
  foreach(_t diffvla plan_cycle_cpp_static plan_cycle_c)
    if(TARGET ${_t})
      get_target_property(_excluded ${_t} EXCLUDE_FROM_ALL)
      if(NOT _excluded)
        string(APPEND _content "$<TARGET_FILE:${_t}>\n")
      endif()
    endif()
  endforeach()
  file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/deploy_binaries.txt CONTENT "${_content}")
endfunction()
