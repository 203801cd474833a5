# Runs rinknav-decode on INPUT and compares stdout with EXPECTED (gpsd-style golden test).
# Regenerate after a reviewed change: rinknav-decode INPUT > INPUT.chk
execute_process(COMMAND ${DECODE} ${INPUT} OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "rinknav-decode exited ${rc}: ${err}")
endif()
file(READ ${EXPECTED} expected)
if(NOT out STREQUAL expected)
  file(WRITE ${EXPECTED}.actual "${out}")
  message(FATAL_ERROR "output differs from ${EXPECTED}; actual written to ${EXPECTED}.actual (diff them)")
endif()
if(NOT err MATCHES "\"class\":\"summary\"")
  message(FATAL_ERROR "no summary line on stderr: ${err}")
endif()
