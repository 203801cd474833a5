add_executable(rinknav-decode decode/main.cpp)
target_link_libraries(rinknav-decode PRIVATE rinknav_protocol nlohmann_json::nlohmann_json)
