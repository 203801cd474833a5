# The estimator: no I/O, driven only by the timestamps it is given.
add_library(rinknav_fusion STATIC
  track.cpp track_filter.cpp clock_sync.cpp skater_ekf.cpp
  consistency.cpp imu_history.cpp still_detector.cpp stroke_rate.cpp stroke_cycle.cpp turn_detector.cpp
  start_alignment.cpp moving_alignment.cpp delayed_loops.cpp delayed_ekf.cpp divergence_guard.cpp
  skater_pipeline.cpp odometer.cpp)
target_include_directories(rinknav_fusion PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(rinknav_fusion PUBLIC rinknav_config Eigen3::Eigen)
