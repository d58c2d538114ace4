moana_module(tracker DEPS moana::appearance moana::geometry moana::mot moana::common Eigen3::Eigen)
