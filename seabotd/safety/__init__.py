"""Safety: pure rules (`rules`) and the watchdog task that applies them (`watchdog`)."""
