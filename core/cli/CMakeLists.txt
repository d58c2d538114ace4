# The offline tool: moana track | eval | synth | calibrate.
add_executable(moana moana_main.cc)
target_link_libraries(moana PRIVATE moana::core moana::eval moana::synth opencv::imgcodecs)
