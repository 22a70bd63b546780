add_library(dvr_weights STATIC model_file.cpp)
dvr_project_target(dvr_weights)
