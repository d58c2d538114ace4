moana_module(eval DEPS moana::mot moana::common moana::geometry Eigen3::Eigen)
