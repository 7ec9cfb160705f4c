"""The study app's screens: welcome, tutorial, designer (practice and task), finish, and a confirm dialog."""
