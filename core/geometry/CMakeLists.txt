moana_module(geometry DEPS moana::common moana::mot Eigen3::Eigen opencv::core opencv::imgproc
                           opencv::video)
