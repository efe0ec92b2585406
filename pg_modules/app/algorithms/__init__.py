"""What each ``algo=`` builds: its actor, critic and loss, and its traits."""
