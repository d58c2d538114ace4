moana_module(eval DEPS moana::mot moana::common)
