# trunnion kin as a user runs it: good lines give exit 0 and one output line each, a bad
# line gives "line N: ..." on stderr and exit 1 while the good ones are still converted.
file(WRITE ${WORK}/kin_good.txt "10 20 5 0 0 1\n-3 4 1 0.3 0.2 0.9\n")
execute_process(COMMAND ${TRUNNION} kin inverse --profile ${PROFILE}
                INPUT_FILE ${WORK}/kin_good.txt RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "kin inverse on good lines exited ${rc}: ${err}")
endif()
string(REGEX MATCHALL "\n" newlines "${out}")
list(LENGTH newlines count)
if(NOT count EQUAL 2)
  message(FATAL_ERROR "expected 2 output lines, got ${count}: ${out}")
endif()

file(WRITE ${WORK}/kin_bad.txt "10 20 5 0 0 1\n1 2 three 0 0 1\n\n# comment\n1 2 3 0 0 0\n")
execute_process(COMMAND ${TRUNNION} kin inverse --profile ${PROFILE}
                INPUT_FILE ${WORK}/kin_bad.txt RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 1)
  message(FATAL_ERROR "kin inverse on bad lines exited ${rc}, expected 1")
endif()
if(NOT err MATCHES "line 2: 'three' is not a finite number" OR NOT err MATCHES "line 5: the nozzle axis")
  message(FATAL_ERROR "unexpected diagnostics: ${err}")
endif()

file(WRITE ${WORK}/kin_fwd.txt "1 2 3 10 20\n1 2 3 4\n")
execute_process(COMMAND ${TRUNNION} kin forward --profile ${PROFILE}
                INPUT_FILE ${WORK}/kin_fwd.txt RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 1 OR NOT err MATCHES "line 2: expected 5 numbers, found 4")
  message(FATAL_ERROR "kin forward: exit ${rc}, stderr ${err}")
endif()
