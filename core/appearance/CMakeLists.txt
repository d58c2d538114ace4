moana_module(appearance DEPS moana::common opencv::core opencv::imgproc)
