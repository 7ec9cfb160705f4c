"""render: offscreen pictures of robots (preview PNG, walk GIF, mesh export) through OSMesa."""
