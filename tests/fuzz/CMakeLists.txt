# libFuzzer targets, one per parser; built with clang by scripts/test (RINKNAV_FUZZ=ON).
foreach(t p3 imu ammc)
  add_executable(fuzz_${t} fuzz_${t}.cpp)
  target_link_libraries(fuzz_${t} PRIVATE rinknav_protocol)
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
