add_library(dvr_graph STATIC
  ir.cpp json.cpp ops.cpp plan.cpp calibration.cpp
  ops/dense.cpp ops/vision.cpp ops/tensor.cpp ops/norm.cpp ops/attention.cpp ops/planning.cpp
  ops/llm.cpp
  passes/memory_plan.cpp
  builders/builder.cpp builders/mlp.cpp builders/e2e.cpp builders/vla.cpp)
dvr_project_target(dvr_graph)
target_link_libraries(dvr_graph PUBLIC dvr_kernels dvr_weights)
