moana_module(tracker DEPS moana::appearance moana::motion moana::geometry moana::mot moana::common Eigen3::Eigen)
