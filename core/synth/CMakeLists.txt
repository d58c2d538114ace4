moana_module(synth DEPS moana::mot moana::common Eigen3::Eigen opencv::imgcodecs)
