"""Control: the state-feedback law (eq. 17), the sinking FSM and the piston limits."""
