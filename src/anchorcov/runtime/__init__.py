"""Every robot its own process: the network runtime over Zenoh."""
