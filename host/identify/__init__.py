"""`kappa identify` on the host: the board session that runs the excitation and records it
(`session`), reading a record back from a capture file (`capture_record`), and the validation
plot (`plot`). The fit itself is kappa.sim.identification's."""
