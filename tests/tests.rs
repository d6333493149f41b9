//! Integration tests: the real server on a loopback port, driven over its websocket, and the
//! dashboard in a real headless Chromium.

mod bridge;
mod browser;
mod cli;
mod gamepad;
mod house;
mod links;
mod peer;
mod ros1;
mod ros1_cmd;
mod safety;
mod server;
mod terrain;
mod util;
mod web;
mod world;
