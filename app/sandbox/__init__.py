"""The interactive sandbox: the window loop and its actions (sandbox, actions), the side panel, and
painting brittleness maps with the mouse."""
