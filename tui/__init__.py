"""tui: the Textual study app that presents study/ and calls sim/ and render/."""
