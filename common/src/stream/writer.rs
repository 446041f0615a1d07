//! The writing end of a stream ([`Writer`]) and a sample loaned to be written in place ([`Loan`]).

use super::error::StreamError;
use super::spec::{SPLIT_SEND_TIMEOUT, StreamSpec};
use core::fmt::Debug;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use std::mem::MaybeUninit;

/// Alignment (bytes) of every stream's payload in shared memory.
pub const PAYLOAD_ALIGNMENT: usize = 64;

/// The writing end of a stream.
pub struct Writer<S: StreamSpec> {
    pub(super) service: String,
    pub(super) capacity: usize,
    pub(super) publisher: Publisher<ipc::Service, [S::Payload], S::Header>,
    pub(super) notifier: Notifier<ipc::Service>,
}

impl<S: StreamSpec> Debug for Writer<S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Writer")
            .field("service", &self.service)
            .finish()
    }
}

impl<S: StreamSpec> Writer<S> {
    /// Sends a sample of `len` elements written in place by `fill(i)` (no intermediate buffer).
    /// Returns the number of readers that received it. Does not notify: call [`Writer::notify`].
    pub fn send_with(
        &self,
        header: S::Header,
        len: usize,
        fill: impl FnMut(usize) -> S::Payload,
    ) -> Result<usize, StreamError> {
        if len > self.capacity {
            return Err(StreamError::TooLong {
                service: self.service.clone(),
                len,
                capacity: self.capacity,
            });
        }
        let mut sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| self.io("loan", e))?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_fn(fill);
        sample.send().map_err(|e| self.send_err(e))
    }

    /// Loans a sample of `len` elements to be written in place (e.g. by a computation that
    /// produces them on the way), then sent with [`Loan::send`]. Dropping the loan sends nothing.
    pub fn loan(&self, len: usize) -> Result<Loan<'_, S>, StreamError> {
        if len > self.capacity {
            return Err(StreamError::TooLong {
                service: self.service.clone(),
                len,
                capacity: self.capacity,
            });
        }
        let sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| self.io("loan", e))?;
        Ok(Loan {
            writer: self,
            sample,
        })
    }

    /// Sends a copy of `data`.
    pub fn send_slice(&self, header: S::Header, data: &[S::Payload]) -> Result<usize, StreamError> {
        if data.len() > self.capacity {
            return Err(StreamError::TooLong {
                service: self.service.clone(),
                len: data.len(),
                capacity: self.capacity,
            });
        }
        let mut sample = self
            .publisher
            .loan_slice_uninit(data.len())
            .map_err(|e| self.io("loan", e))?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(data);
        sample.send().map_err(|e| self.send_err(e))
    }

    /// Wakes the stream's readers.
    pub fn notify(&self) -> Result<usize, StreamError> {
        self.notifier.notify().map_err(|e| self.io("notify", e))
    }

    /// Delivers history to readers that joined since the last send. iceoryx2 delivers history only
    /// inside the writer's `send` or `update_connections`: a writer that sends rarely (the model, a
    /// topology frame while no split happens, positions while the producer waits for frame
    /// acknowledgements) must call this in every wait loop, or a reader that joins meanwhile waits
    /// forever for a sample that is already in history.
    pub fn update_connections(&self) -> Result<(), StreamError> {
        self.publisher
            .update_connections()
            .map_err(|e| self.io("update_connections", e))
    }

    /// Largest slice this writer accepts.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    fn io(&self, op: &'static str, e: impl Debug) -> StreamError {
        StreamError::Io {
            service: self.service.clone(),
            op,
            reason: format!("{e:?}"),
        }
    }

    fn send_err(&self, e: impl Debug) -> StreamError {
        let reason = format!("{e:?}");
        if reason.contains("UnableToDeliver") {
            StreamError::Undelivered {
                service: self.service.clone(),
                timeout: SPLIT_SEND_TIMEOUT,
                reason,
            }
        } else {
            StreamError::Io {
                service: self.service.clone(),
                op: "send",
                reason,
            }
        }
    }
}

/// A sample loaned from a [`Writer`], written in place, then sent.
pub struct Loan<'w, S: StreamSpec> {
    writer: &'w Writer<S>,
    sample: SampleMutUninit<ipc::Service, [MaybeUninit<S::Payload>], S::Header>,
}

impl<S: StreamSpec> Debug for Loan<'_, S> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Loan")
            .field("service", &self.writer.service)
            .field("len", &self.sample.payload().len())
            .finish()
    }
}

impl<S: StreamSpec> Loan<'_, S> {
    /// The sample's elements, uninitialised, in shared memory.
    pub fn payload_mut(&mut self) -> &mut [MaybeUninit<S::Payload>] {
        self.sample.payload_mut()
    }

    /// Sends the sample with `header`. Returns the number of readers that received it. Does not
    /// notify: call [`Writer::notify`].
    ///
    /// # Safety
    /// Every element of [`Loan::payload_mut`] has been written.
    pub unsafe fn send(mut self, header: S::Header) -> Result<usize, StreamError> {
        *self.sample.user_header_mut() = header;
        // SAFETY: every element is initialised (the caller's contract).
        let sample = unsafe { self.sample.assume_init() };
        sample.send().map_err(|e| self.writer.send_err(e))
    }
}
