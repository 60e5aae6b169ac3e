"""Print preparation: the face each part rests on, and parts laid out on print beds."""
