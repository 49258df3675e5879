"""Results: loading saved runs, figures, controller export and the live monitor."""
