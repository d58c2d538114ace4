moana_module(appearance DEPS moana::common opencv::core opencv::imgproc)
# sqrt() never sees a negative input here; without errno the compiler can
# vectorise the distance loops (results unchanged: IEEE sqrt is exact).
target_compile_options(moana_appearance PRIVATE -fno-math-errno)
