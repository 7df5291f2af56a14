"""What the FDI emits for each engine result, shared by fdi_node and replay: the rate,
/diagnostics and the test statistics (`fdi_outputs`), the diagnostic statuses (`reporting`)."""
