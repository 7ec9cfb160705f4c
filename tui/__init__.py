"""tui: the Textual study app that presents study/ and calls sim/ and render/.

``tui.app.StudyApp`` runs one participant's protocol (screens in
``tui.screens``, widgets in ``tui.widgets``, one stylesheet ``study.tcss``);
simulations run in a worker process (``tui.simulation``), pictures on a
render thread (``tui.rendering``) and made into terminal cells (``tui.cells``),
their frames kept out of the garbage collector's scans (``tui.memory``); ``tui.replay`` drives the real app through
Textual's Pilot from a replay script; ``tui.cli`` adds ``evorobogami study``
and ``evorobogami replay``.
"""
