# trunnion sim --report DIR as the README and the issue have it: the whole dry-run report in
# DIR, the JSON report inside it with the board's figures, and underruns in the page.
file(REMOVE_RECURSE ${WORK}/cli_sim_report)
execute_process(COMMAND ${TRUNNION} sim --profile ${PROFILE} ${JOB} --report ${WORK}/cli_sim_report
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "sim --report exited ${rc}: ${err}")
endif()
foreach(name index.html report.json joint_positions.svg preview_tilt.svg)
  if(NOT EXISTS ${WORK}/cli_sim_report/${name})
    message(FATAL_ERROR "sim --report DIR did not write ${name}")
  endif()
endforeach()
file(READ ${WORK}/cli_sim_report/report.json json)
string(JSON underruns GET "${json}" simulation underruns)
file(READ ${WORK}/cli_sim_report/index.html html)
if(NOT html MATCHES "data-key=\"simulation.underruns\" data-value=\"${underruns}\"")
  message(FATAL_ERROR "index.html does not show the board's ${underruns} underruns")
endif()

# Two places for one report is refused before anything is planned.
execute_process(COMMAND ${TRUNNION} sim --profile ${PROFILE} ${JOB} --report ${WORK}/a
                        --report-dir ${WORK}/b RESULT_VARIABLE rc ERROR_VARIABLE err)
if(rc EQUAL 0 OR NOT err MATCHES "two places for one report")
  message(FATAL_ERROR "--report DIR with another --report-dir: exit ${rc}, stderr ${err}")
endif()
