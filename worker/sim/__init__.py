"""The simulated worker backend: trials in the compiled simulator."""
