add_library(dvr_runtime STATIC session.cpp model_gen.cpp)
dvr_project_target(dvr_runtime)
target_link_libraries(dvr_runtime PUBLIC dvr_graph OpenMP::OpenMP_CXX Threads::Threads)

add_executable(diffvla cli/diffvla.cpp cli/args.cpp)
dvr_project_target(diffvla)
target_link_libraries(diffvla PRIVATE dvr_runtime)
