moana_module(mot DEPS moana::common)
