# libFuzzer targets, one per parser; built with clang by scripts/test (RINKNAV_FUZZ=ON).
foreach(t p3 imu ammc messages recording)
  add_executable(fuzz_${t} fuzz_${t}.cpp)
  target_link_libraries(fuzz_${t} PRIVATE rinknav_protocol)
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
add_executable(fuzz_config fuzz_config.cpp)
target_link_libraries(fuzz_config PRIVATE rinknav_config)
target_link_options(fuzz_config PRIVATE -fsanitize=fuzzer,address,undefined)
# The resolver alone (its file has no Asio or Beast).
add_executable(fuzz_static fuzz_static.cpp ${PROJECT_SOURCE_DIR}/server/net/static_files.cpp)
target_include_directories(fuzz_static PRIVATE ${PROJECT_SOURCE_DIR})
target_link_options(fuzz_static PRIVATE -fsanitize=fuzzer,address,undefined)
