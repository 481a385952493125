"""Scene data for hgjax: object meshes and MJCF writing, kept apart from the jitted core."""
