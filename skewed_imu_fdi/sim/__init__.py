"""The simulator: sensor errors, faults and motions (`sensor_model`), scenarios from
parameter files (`scenario`) and what it reports about its faults (`fault_reports`)."""
