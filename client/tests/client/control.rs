//! [`ControlClient`] against a real `vibroplant serve`: every call, a
//! refusal, and a prefix nobody serves; a controller beyond the services' maximum.

use std::time::Duration;

use vibroplant_client::testing::{TestServer, unique_prefix};
use vibroplant_client::{ClientError, ControlClient, ControlError, flags};

type TestResult = Result<(), Box<dyn core::error::Error>>;

/// Generous: only bounds a wait that would otherwise hang a broken test.
const PATIENCE: Duration = Duration::from_secs(30);

fn message(response: &vibroplant_client::ControlResponse) -> String {
    response.message().expect("UTF-8").to_owned()
}

#[test]
fn no_server_names_the_control_service_and_the_command() {
    let prefix = unique_prefix("control-nobody");
    let err = ControlClient::builder()
        .prefix(&prefix)
        .create()
        .expect_err("nobody serves the prefix");
    assert!(
        matches!(err, ControlError::ServerNotRunning { .. }),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        format!(
            "no vibroplant server on prefix `{prefix}`: service `{prefix}/control` does not \
             exist; start one with `vibroplant serve --prefix {prefix}`"
        )
    );
}

/// A real-time server and a control client of it.
fn controlled_realtime_server() -> Result<(TestServer, ControlClient), Box<dyn core::error::Error>>
{
    let server = TestServer::builder()
        .set("server.mode", "realtime")
        .spawn()?;
    let control = ControlClient::builder()
        .prefix(server.prefix())
        .timeout(PATIENCE)
        .create()?;
    Ok((server, control))
}

#[test]
fn pause_resume_reset_status_and_set_are_answered_and_seen_in_the_states() -> TestResult {
    let (server, control) = controlled_realtime_server()?;
    let mut client = server.client_builder().server_timeout(PATIENCE).create()?;
    let mut state_where = |what: &str, pred: &dyn Fn(&vibroplant_client::PlantState) -> bool| {
        for _ in 0..1_000_000 {
            let state = client.next_state(PATIENCE).expect("a state");
            if pred(&state) {
                return state;
            }
        }
        panic!("no state {what}");
    };

    let status = control.status()?;
    assert!(status.is_ok());
    assert!(message(&status).starts_with("running, tick "), "{status:?}");

    let paused = control.pause()?;
    assert!(
        message(&paused).starts_with("paused at tick "),
        "{paused:?}"
    );
    state_where("paused", &|s| s.flags & flags::PAUSED != 0);
    assert!(message(&control.status()?).starts_with("paused, tick "));

    let resumed = control.resume()?;
    assert!(
        message(&resumed).starts_with("resumed at tick "),
        "{resumed:?}"
    );
    state_where("running", &|s| s.flags & flags::PAUSED == 0);

    let set = control.set("plant.m_a", "70")?;
    assert!(
        message(&set).starts_with("plant.m_a = 70 from tick "),
        "{set:?}"
    );

    // 1 s of ticks before the reset: the stream's restart shows in the ticks even if
    // the one `RESET` sample left the client's 0.1 s queue while the test waited for
    // the answer.
    let before = state_where("past tick 10000", &|s| s.tick > 10_000).tick;
    let reset = control.reset()?;
    assert_eq!(message(&reset), "reset: the plant is at rest at tick 0");
    let restarted = state_where("reset", &|s| s.flags & flags::RESET != 0 || s.tick < before);
    assert!(restarted.tick < before, "{restarted:?} after tick {before}");
    Ok(())
}

#[test]
fn an_invalid_set_is_refused_with_the_servers_reason() -> TestResult {
    let (_server, control) = controlled_realtime_server()?;
    let err = control.set("plant.m_a", "-5").expect_err("a negative mass");
    let ControlError::Refused { message } = &err else {
        panic!("{err:?}");
    };
    assert!(
        message.contains("plant.m_a") && message.contains("> 0"),
        "{message}"
    );
    assert_eq!(err.to_string(), format!("refused: {message}"));
    let err = control
        .set("server.mode", "fast")
        .expect_err("needs a restart");
    assert!(matches!(err, ControlError::Refused { .. }), "{err:?}");
    // A key that does not fit the request is refused before anything is sent.
    let long = "k".repeat(65);
    let err = control.set(&long, "1").expect_err("too long");
    assert!(matches!(err, ControlError::Text { .. }), "{err:?}");
    // Nothing changed: the server still runs and answers.
    assert!(message_of_status(&control)?.starts_with("running, tick "));
    Ok(())
}

fn message_of_status(control: &ControlClient) -> Result<String, ControlError> {
    Ok(message(&control.status()?))
}

/// The force service takes `FORCE_MAX_PUBLISHERS` controllers: the next one is told so
/// (and what to do), not handed iceoryx2's `ExceedsMaxSupportedPublishers`.
#[test]
fn a_controller_beyond_the_maximum_is_told_the_service_is_full_and_the_fix() -> TestResult {
    let server = TestServer::builder().spawn()?;
    let controllers = (0..vibroplant_client::FORCE_MAX_PUBLISHERS)
        .map(|_| server.client_builder().create())
        .collect::<Result<Vec<_>, _>>()?;
    let err = server.client_builder().create().unwrap_err();
    let ClientError::TooManyControllers { service, max, .. } = &err else {
        panic!("expected TooManyControllers, got {err:?}");
    };
    assert_eq!(&**service, format!("{}/force", server.prefix()));
    assert_eq!(*max, controllers.len());
    let text = err.to_string();
    assert!(text.contains("at most 8 controllers"), "{text}");
    assert!(text.contains("stop one of them"), "{text}");
    assert!(!text.contains("ExceedsMaxSupportedPublishers"), "{text}");
    drop(controllers);
    // A place is free again.
    server.client_builder().create()?;
    Ok(())
}
