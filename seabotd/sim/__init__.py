"""The simulated float: physics and byte-exact device emulators behind the drivers' seams."""
