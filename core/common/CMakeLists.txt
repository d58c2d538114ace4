moana_module(common DEPS absl::status absl::statusor absl::strings absl::str_format Eigen3::Eigen)
