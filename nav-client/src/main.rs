//! `nav-client`: not implemented yet (issue #3). Exits with status 2 so that nothing
//! mistakes it for a working client.
fn main() {
    eprintln!("nav-client: the navigation client is not implemented yet (issue #3)");
    std::process::exit(2);
}
