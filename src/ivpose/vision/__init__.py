"""From images to detections: square detector, guaranteed association, tracking."""
