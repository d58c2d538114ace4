moana_module(motion DEPS moana::common Eigen3::Eigen opencv::core opencv::imgproc opencv::video
                         opencv::calib3d)
