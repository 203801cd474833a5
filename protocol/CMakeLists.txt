# Pure codecs: no Asio, no sockets, no clocks (bytes in, values out).
add_library(rinknav_protocol STATIC
  errc.cpp p3.cpp imu.cpp time_parse.cpp ammc.cpp messages.cpp recording.cpp bridge_hello.cpp)
target_include_directories(rinknav_protocol PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rinknav_protocol PUBLIC nlohmann_json::nlohmann_json)
