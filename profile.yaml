profile: smoke
