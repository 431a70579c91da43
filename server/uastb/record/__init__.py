"""Recording, replay and after-action review of training sessions."""
