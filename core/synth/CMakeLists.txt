moana_module(synth DEPS moana::common Eigen3::Eigen opencv::core opencv::imgproc opencv::imgcodecs)
