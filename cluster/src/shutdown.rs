//! A shutdown signal many tasks wait on (mini-redis's `Shutdown`).

use std::future::Future;
use tokio::sync::watch;

/// The side that fires the signal. Dropping it fires it too.
#[derive(Debug)]
pub struct ShutdownTrigger(watch::Sender<bool>);

/// The side that waits; clone it for every task.
#[derive(Debug, Clone)]
pub struct Shutdown(watch::Receiver<bool>);

/// A new signal, not yet fired.
pub fn channel() -> (ShutdownTrigger, Shutdown) {
    let (sender, receiver) = watch::channel(false);
    (ShutdownTrigger(sender), Shutdown(receiver))
}

impl ShutdownTrigger {
    /// Fires the signal; every [`Shutdown::wait`] resolves.
    pub fn fire(&self) {
        self.0.send_replace(true);
    }

    /// Another waiting side of this signal.
    pub fn subscribe(&self) -> Shutdown {
        Shutdown(self.0.subscribe())
    }
}

impl Shutdown {
    /// Whether the signal has fired (or its trigger is gone).
    pub fn is_fired(&self) -> bool {
        *self.0.borrow() || self.0.has_changed().is_err()
    }

    /// Resolves once the signal fires or its trigger is dropped. The future owns its own
    /// receiver, so it can be handed to a spawned task.
    pub fn wait(&self) -> impl Future<Output = ()> + Send + 'static {
        let mut receiver = self.0.clone();
        async move {
            let _ = receiver.wait_for(|fired| *fired).await;
        }
    }

    /// A signal that fires on Ctrl-C or SIGTERM, for a role run as its own process.
    pub fn on_terminate() -> (ShutdownTrigger, Self) {
        let (trigger, shutdown) = channel();
        let sender = trigger.0.clone();
        tokio::spawn(async move {
            terminated().await;
            sender.send_replace(true);
        });
        (trigger, shutdown)
    }
}

/// Resolves on Ctrl-C or SIGTERM.
pub async fn terminated() {
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(signal) => signal,
                Err(_) => return std::future::pending().await,
            };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn waiting_resolves_when_fired_or_dropped() {
        let (trigger, shutdown) = channel();
        assert!(!shutdown.is_fired());
        let waiting = tokio::spawn(shutdown.wait());
        trigger.fire();
        waiting.await.expect("the wait resolves");
        assert!(shutdown.is_fired());

        let (trigger, shutdown) = channel();
        let waiting = tokio::spawn(shutdown.wait());
        drop(trigger);
        waiting.await.expect("a dropped trigger fires");
        assert!(shutdown.is_fired());
    }
}
