"""Running a session: schedule, trials, control loop, safety, handwheel drivers, recording."""
