"""The shared vocabulary of smatui: errors, phases, run status, fault records, the force-window rule,
the thermal model, clocks and input limits. It imports nothing else of smatui, so every layer may use it."""
